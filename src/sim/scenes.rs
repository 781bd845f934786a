//! Built-in scenes, deterministic from a seed, after the paper's three
//! simulations (section 7.1): jittered lattices of fluid carrying a
//! concentration field, each with the container, inflows, sinks and emitters
//! the GPU solver (`crate::sim::sph`) runs it in. `--time T` simulates a scene to
//! time T before it is rendered; time 0 is the state built here.

use crate::data::camera::Camera;
use crate::data::particles::ParticleSet;
use crate::data::transfer::TransferFunction;
use crate::sim::sph::{self, SimSetup, Spawn, FAR};
use crate::Result;
use rand::{Rng, SeedableRng};

pub const SCENES: &[&str] = &["dam", "fountain", "tsensor"];
pub const DEFAULT_SEED: u64 = 20110601;

/// A scene: its particles and the view and colours that show its field well.
pub struct Scene {
    pub name: String,
    pub particles: ParticleSet,
    pub camera: Camera,
    pub transfer: TransferFunction,
    /// Field rendered by default.
    pub field: String,
    /// How the solver runs it.
    pub sim: SimSetup,
}

const REST_DENSITY: f32 = 1000.0;

/// Fills the lattice of spacing `s` over `[lo, hi]` with particles where
/// `inside` returns `Some((concentration, support))`, jittered by 10 % of s.
fn fill(
    lo: [f32; 3],
    hi: [f32; 3],
    s: f32,
    seed: u64,
    mut inside: impl FnMut([f32; 3]) -> Option<(f32, f32)>,
) -> ParticleSet {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / s).floor() as i64 + 1);
    let mut set = ParticleSet::default();
    let mut conc = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let base = [
                    lo[0] + i as f32 * s,
                    lo[1] + j as f32 * s,
                    lo[2] + k as f32 * s,
                ];
                let jitter: [f32; 3] = [
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.1),
                ];
                let p = [
                    base[0] + jitter[0] * s,
                    base[1] + jitter[1] * s,
                    base[2] + jitter[2] * s,
                ];
                if let Some((c, h)) = inside(p) {
                    set.positions.push(p);
                    set.support.push(h);
                    conc.push(c);
                }
            }
        }
    }
    let n = set.len();
    set.fields.push(("concentration".into(), conc));
    set.fields
        .push(("mass".into(), vec![REST_DENSITY * s * s * s; n]));
    set.fields.push(("density".into(), vec![REST_DENSITY; n]));
    set
}

fn smooth_step01(x: f32) -> f32 {
    let t = x.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A dam break shortly after release (about 130k particles): the column has
/// slumped into a front, and a diffusion layer separates two concentrations.
pub fn dam(seed: u64) -> Scene {
    dam_at(seed, 1.0)
}

/// The dam with its lattice spacing `coarsen` times the default (tests run coarse copies).
pub fn dam_at(seed: u64, coarsen: f32) -> Scene {
    let s = 0.01f32 * coarsen;
    let h = 2.0 * s;
    let height = |x: f32| -> f32 {
        if x < 0.35 {
            0.45
        } else {
            let u = (x - 0.35) / 0.65;
            0.45 - 0.37 * smooth_step01(u).powf(0.7)
        }
    };
    let particles = fill([0.0, 0.0, 0.0], [1.0, 0.5, 0.4], s, seed, |p| {
        let top = height(p[0]);
        if p[1] > top {
            return None;
        }
        let layer = 0.48 * top + 0.025 * (std::f32::consts::TAU * 1.5 * p[2] / 0.4).sin();
        let c = 0.5 * (1.0 + ((p[1] - layer) / 0.03).tanh());
        Some((c, h))
    });
    // A closed tank around the lattice, half a spacing beyond its outer rows.
    let g = 0.5 * s;
    let (w, d, top) = (1.0f32, 0.4f32, 1.0f32);
    let solids = vec![
        sph::solid_box([-FAR, -FAR, -FAR], [-g, FAR, FAR]),
        sph::solid_box([w + g, -FAR, -FAR], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, -FAR, -FAR], [FAR, -g, FAR]),
        sph::solid_box([-FAR, top, -FAR], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, -FAR, -FAR], [FAR, FAR, -g]),
        sph::solid_box([-FAR, -FAR, d + g], [FAR, FAR, FAR]),
    ];
    let speed = (2.0 * 9.81f32 * 0.45).sqrt();
    let sim = setup_for(
        &particles,
        s,
        SimSetup {
            spacing: s,
            gravity: [0.0, -9.81, 0.0],
            rest_density: REST_DENSITY,
            diffusion: 1.0e-4,
            reference_speed: speed,
            solids,
            domain: ([-s, -s, -s], [w + s, top + s, d + s]),
            dt: SimSetup::cfl_dt(h, speed),
            ..SimSetup::default()
        },
        |_| [0.0; 3],
    );
    Scene {
        sim,
        name: "dam".into(),
        particles,
        camera: Camera {
            position: [1.75, 0.95, 1.45],
            target: [0.47, 0.17, 0.2],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 38.0,
            ortho: false,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// Two jets of different concentration arcing into a shared pool (about 60k
/// particles); the jets carry coarser particles (larger support) than the pool.
pub fn fountain(seed: u64) -> Scene {
    fountain_at(seed, 1.0)
}

/// Where along their arcs (u in [0, 1]) the jets leave their nozzles: high
/// enough that the nozzle's disc clears the pool's rim.
const JET_NOZZLE_U: f32 = 0.08;

/// Jet time of flight T: the parabola below is the ballistic path
/// x = x0 + vx t, y = y0 + vy t - g t^2 / 2 with u = t / T.
fn jet_flight_time() -> f32 {
    (3.6f32 / 9.81).sqrt()
}

/// Velocity on the jet of `side` (-1 left, +1 right) at parameter u.
fn jet_velocity(side: f32, u: f32) -> [f32; 3] {
    let t = jet_flight_time();
    [-side * 0.5 / t, 1.8 * (1.0 - 2.0 * u) / t, 0.0]
}

/// The fountain with its lattice spacing `coarsen` times the default.
pub fn fountain_at(seed: u64, coarsen: f32) -> Scene {
    let s = 0.012f32 * coarsen;
    let pool_r = 0.45f32;
    let jet_r = 0.06f32;
    // Parabolic jets from nozzles on the pool's rim (x = -+0.5) arcing inward
    // over an apex at y = 0.55 and landing together in the pool's centre.
    let jet_distance = |p: [f32; 3], side: f32| -> f32 {
        let mut best = f32::INFINITY;
        // From the nozzle (where the solver's emitter sits) to the pool.
        for k in 0..=40 {
            let u = JET_NOZZLE_U + (1.0 - JET_NOZZLE_U) * k as f32 / 40.0;
            let q = [side * 0.5 * (1.0 - u), 0.1 + 1.8 * u * (1.0 - u), 0.0];
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            best = best.min(d);
        }
        // Nothing upstream of the nozzle's plane.
        let q = [
            side * 0.5 * (1.0 - JET_NOZZLE_U),
            0.1 + 1.8 * JET_NOZZLE_U * (1.0 - JET_NOZZLE_U),
            0.0,
        ];
        let v = jet_velocity(side, JET_NOZZLE_U);
        if (p[0] - q[0]) * v[0] + (p[1] - q[1]) * v[1] < 0.0 {
            return f32::INFINITY;
        }
        best
    };
    let particles = fill([-0.6, 0.0, -0.46], [0.6, 0.62, 0.46], s, seed, |p| {
        let r = (p[0] * p[0] + p[2] * p[2]).sqrt();
        if p[1] <= 0.1 && r <= pool_r {
            let c = 0.5 + 0.5 * (p[0] / 0.12).tanh() * (1.0 - (-(0.1 - p[1]) / 0.05).exp() * 0.6);
            return Some((c, 2.0 * s));
        }
        if p[1] > 0.1 {
            let (dl, dr) = (jet_distance(p, -1.0), jet_distance(p, 1.0));
            if dl.min(dr) <= jet_r {
                // Mixing where the jets meet: blend by relative distance.
                let c = smooth_step01(0.5 + (dl - dr) / (4.0 * jet_r));
                return Some((c, 2.4 * s));
            }
        }
        None
    });
    // The pool: a floor, a low ring wall; jets from nozzles outside the ring
    // (emitters where the jets clear its rim); an outer tank with
    // sinks along its floor edges for what spills, and a drain in the pool.
    let g = 0.5 * s;
    let rim_top = 0.1 + s;
    let box_edge = 0.72f32;
    let solids = vec![
        sph::solid_box([-FAR, -FAR, -FAR], [FAR, -g, FAR]),
        sph::solid_ring(0.0, 0.0, pool_r + g, pool_r + g + 0.03, -FAR, rim_top),
        sph::solid_box([-FAR, -FAR, -FAR], [-box_edge, FAR, FAR]),
        sph::solid_box([box_edge, -FAR, -FAR], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, -FAR, -FAR], [FAR, FAR, -box_edge]),
        sph::solid_box([-FAR, -FAR, box_edge], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, 1.3, -FAR], [FAR, FAR, FAR]),
    ];
    let gutter = box_edge - 0.1;
    let zones = vec![
        sph::sink([-0.1, -FAR, -0.1], [0.1, 0.0, 0.1]),
        sph::sink([-FAR, -FAR, -FAR], [-gutter, 0.05, FAR]),
        sph::sink([gutter, -FAR, -FAR], [FAR, 0.05, FAR]),
        sph::sink([-FAR, -FAR, -FAR], [FAR, 0.05, -gutter]),
        sph::sink([-FAR, -FAR, gutter], [FAR, 0.05, FAR]),
    ];
    let jet_h = 2.4 * s;
    let (jet_mass, _) = sph::calibrated_mass(s, jet_h, REST_DENSITY);
    let u_emit = JET_NOZZLE_U;
    let mut spawn = Vec::new();
    for side in [-1.0f32, 1.0] {
        let centre = [
            side * 0.5 * (1.0 - u_emit),
            0.1 + 1.8 * u_emit * (1.0 - u_emit),
            0.0,
        ];
        let v = jet_velocity(side, u_emit);
        let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
        // The nozzle's disc, perpendicular to the jet: axes z and (v x z) / |v|.
        let e2 = [v[1] / speed, -v[0] / speed, 0.0];
        let reach = (jet_r / s).floor() as i32;
        for a in -reach..=reach {
            for b in -reach..=reach {
                let (fa, fb) = (a as f32 * s, b as f32 * s);
                if fa * fa + fb * fb <= jet_r * jet_r {
                    spawn.push(Spawn {
                        position: [centre[0] + fb * e2[0], centre[1] + fb * e2[1], fa],
                        support: jet_h,
                        velocity: v,
                        concentration: if side < 0.0 { 0.0 } else { 1.0 },
                        mass: jet_mass,
                    });
                }
            }
        }
    }
    let v_emit = jet_velocity(1.0, u_emit);
    let emit_speed = (v_emit[0] * v_emit[0] + v_emit[1] * v_emit[1]).sqrt();
    let speed = 3.1f32;
    let (emit_every, dt) = emission_schedule(s, emit_speed, SimSetup::cfl_dt(2.0 * s, speed));
    let sim = setup_for(
        &particles,
        s,
        SimSetup {
            spacing: s,
            gravity: [0.0, -9.81, 0.0],
            rest_density: REST_DENSITY,
            diffusion: 5.0e-4,
            reference_speed: speed,
            solids,
            zones,
            domain: (
                [-box_edge - s, -s, -box_edge - s],
                [box_edge + s, 1.3 + s, box_edge + s],
            ),
            spawn,
            emit_every,
            dt,
            ..SimSetup::default()
        },
        |p| {
            // Jet particles fly along their arc: the velocity at the nearest point.
            if p[1] <= 0.1 {
                return [0.0; 3];
            }
            let mut best = (f32::INFINITY, -1.0f32, 0.0f32);
            for side in [-1.0f32, 1.0] {
                for k in 0..=200 {
                    let u = JET_NOZZLE_U + (1.0 - JET_NOZZLE_U) * k as f32 / 200.0;
                    let q = [side * 0.5 * (1.0 - u), 0.1 + 1.8 * u * (1.0 - u), 0.0];
                    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    if d < best.0 {
                        best = (d, side, u);
                    }
                }
            }
            jet_velocity(best.1, best.2)
        },
    );
    Scene {
        sim,
        name: "fountain".into(),
        particles,
        camera: Camera {
            position: [0.35, 0.95, 1.9],
            target: [0.0, 0.28, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// A T-shaped micro channel (about 50k particles): inflows of concentration 0
/// and 1 from left and right, mixing by diffusion along the outlet. The
/// channel was primed with the left stream: below y = -0.35 the outlet still
/// holds it, and the mixed stream's front moves down as the run goes on.
pub fn tsensor(seed: u64) -> Scene {
    tsensor_at(seed, 1.0)
}

/// The T-sensor with its lattice spacing `coarsen` times the default.
pub fn tsensor_at(seed: u64, coarsen: f32) -> Scene {
    let s = 0.0076f32 * coarsen;
    let w = 0.1f32;
    let h = 2.0 * s;
    let diffusion = 6.0e-4f32;
    let particles = fill([-0.6, -1.0, 0.0], [0.6, w, w], s, seed, |p| {
        let in_arm = p[1] >= 0.0 && p[1] <= w;
        let in_outlet = p[1] < 0.0 && p[0].abs() <= 0.5 * w;
        if !(in_arm || in_outlet) || p[2] < 0.0 || p[2] > w {
            return None;
        }
        // Distance travelled since the streams met (the junction at x = 0).
        let travelled = if in_arm {
            -(p[0].abs() - 0.5 * w).max(0.0)
        } else {
            -p[1]
        };
        let c = if travelled < 0.0 {
            if p[0] < 0.0 {
                0.0
            } else {
                1.0
            }
        } else if p[1] < FRONT {
            0.0
        } else {
            let width = (4.0 * diffusion * (travelled + 0.01)).sqrt();
            0.5 * (1.0 + erf(p[0] / width))
        };
        Some((c, h))
    });
    // Walls half a spacing beyond the lattice (front, back, top, the arms'
    // floors, which are also the outlet's sides); open ends: kinematic inflow
    // zones with emitters at x = -+0.6, a sink below the outlet (y < -1).
    let g = 0.5 * s;
    let half = 0.5 * w;
    let solids = vec![
        sph::solid_box([-FAR, -FAR, -FAR], [FAR, FAR, -g]),
        sph::solid_box([-FAR, -FAR, w + g], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, w + g, -FAR], [FAR, FAR, FAR]),
        sph::solid_box([-FAR, -FAR, -FAR], [-half - g, -g, FAR]),
        sph::solid_box([half + g, -FAR, -FAR], [FAR, -g, FAR]),
    ];
    let inflow_speed = 0.5f32;
    let zone_depth = 2.5 * s;
    let zones = vec![
        sph::inflow(
            [-FAR, -FAR, -FAR],
            [-0.6 + zone_depth, FAR, FAR],
            [inflow_speed, 0.0, 0.0],
            0.0,
        ),
        sph::inflow(
            [0.6 - zone_depth, -FAR, -FAR],
            [FAR, FAR, FAR],
            [-inflow_speed, 0.0, 0.0],
            1.0,
        ),
        sph::sink([-FAR, -FAR, -FAR], [FAR, -1.0 - s, FAR]),
    ];
    let (mass, _) = sph::calibrated_mass(s, h, REST_DENSITY);
    let mut spawn = Vec::new();
    let rows = (w / s).floor() as i32;
    for (x, vx, c) in [(-0.6f32, inflow_speed, 0.0f32), (0.6, -inflow_speed, 1.0)] {
        for k in 0..=rows {
            for j in 0..=rows {
                spawn.push(Spawn {
                    position: [x, j as f32 * s, k as f32 * s],
                    support: h,
                    velocity: [vx, 0.0, 0.0],
                    concentration: c,
                    mass,
                });
            }
        }
    }
    // The outlet carries both inflows: twice their speed.
    let speed = 2.0 * inflow_speed;
    let (emit_every, dt) = emission_schedule(s, inflow_speed, SimSetup::cfl_dt(h, speed));
    let sim = setup_for(
        &particles,
        s,
        SimSetup {
            spacing: s,
            gravity: [0.0, 0.0, 0.0],
            rest_density: REST_DENSITY,
            diffusion,
            reference_speed: speed,
            solids,
            zones,
            domain: ([-0.6 - 3.0 * s, -1.3, -s], [0.6 + 3.0 * s, w + s, w + s]),
            spawn,
            emit_every,
            dt,
            ..SimSetup::default()
        },
        // Plug flow: inward along the arms, down the outlet.
        |p| {
            if p[1] < 0.0 {
                [0.0, -speed, 0.0]
            } else if p[0] < -half {
                [inflow_speed, 0.0, 0.0]
            } else if p[0] > half {
                [-inflow_speed, 0.0, 0.0]
            } else {
                [0.0, -inflow_speed, 0.0]
            }
        },
    );
    Scene {
        sim,
        name: "tsensor".into(),
        particles,
        camera: Camera {
            position: [0.75, 0.45, 1.9],
            target: [0.0, -0.38, 0.05],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// Where the mixed stream's front stands in the T-sensor's outlet at time 0.
const FRONT: f32 = -0.35;

/// Emit every `m` steps, m the smallest count whose step is within the CFL
/// step, so that each layer has moved exactly one spacing when the next comes.
fn emission_schedule(s: f32, speed: f32, dt_cfl: f32) -> (u32, f32) {
    let m = (s / (speed * dt_cfl) - 1e-3).ceil().max(1.0) as u32;
    (m, s / (speed * m as f32))
}

/// Fills in the per-particle parts of `setup` (masses calibrated for each
/// particle's support on the lattice of spacing `s`, initial velocities) and
/// the constraint constants of its finest lattice.
fn setup_for(
    set: &ParticleSet,
    s: f32,
    mut setup: SimSetup,
    velocity: impl Fn([f32; 3]) -> [f32; 3],
) -> SimSetup {
    let mut cache: Vec<(f32, f32)> = Vec::new();
    setup.masses = set
        .support
        .iter()
        .map(|h| {
            if let Some((_, m)) = cache.iter().find(|(k, _)| k == h) {
                return *m;
            }
            let (m, _) = sph::calibrated_mass(s, *h, setup.rest_density);
            cache.push((*h, m));
            m
        })
        .collect();
    setup.initial_velocity = set.positions.iter().map(|p| velocity(*p)).collect();
    let h_min = set.support.iter().fold(f32::INFINITY, |a, b| a.min(*b));
    let (relaxation, tensile) = SimSetup::constraint_constants(s, h_min, setup.rest_density);
    setup.relaxation = relaxation;
    setup.tensile = tensile;
    setup
}

/// Abramowitz-Stegun 7.1.26 (|error| < 1.5e-7), enough for a scene's profile.
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.3275911 * x.abs());
    let y = 1.0
        - (((((1.061_405_4 * t - 1.453_152_1) * t) + 1.421_413_8) * t - 0.284_496_72) * t
            + 0.254_829_6)
            * t
            * (-x * x).exp();
    y.copysign(x)
}

pub fn by_name(name: &str, seed: u64) -> Result<Scene> {
    by_name_at(name, seed, 1.0)
}

/// A scene with its lattice spacing `coarsen` times the default (fewer particles).
pub fn by_name_at(name: &str, seed: u64, coarsen: f32) -> Result<Scene> {
    if !(coarsen > 0.0 && coarsen.is_finite()) {
        return Err(crate::Error::Invalid(format!(
            "coarsening {coarsen}: give a positive factor"
        )));
    }
    match name {
        "dam" => Ok(dam_at(seed, coarsen)),
        "fountain" => Ok(fountain_at(seed, coarsen)),
        "tsensor" => Ok(tsensor_at(seed, coarsen)),
        other => Err(crate::Error::Invalid(format!(
            "unknown scene '{other}'; choose one of {}",
            SCENES.join(", ")
        ))),
    }
}

/// A random set for tests: `n` particles uniform in the unit cube with
/// supports in `[h_min, h_max]` (log-uniform) and a smooth field.
pub fn random_set(n: usize, h_min: f32, h_max: f32, seed: u64) -> ParticleSet {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut set = ParticleSet::default();
    let mut field = Vec::with_capacity(n);
    for _ in 0..n {
        let p: [f32; 3] = [rng.gen(), rng.gen(), rng.gen()];
        let t: f32 = rng.gen();
        let h = h_min * (h_max / h_min).powf(t);
        set.positions.push(p);
        set.support.push(h);
        field.push((3.0 * p[0]).sin() + p[1] * p[2]);
    }
    set.fields.push(("value".into(), field));
    set
}
