//! Built-in scenes, deterministic from a seed, standing in for the paper's
//! three simulations (section 7.1) until the solver of issue 6 drives them:
//! jittered lattices of fluid carrying a concentration field.

use crate::camera::Camera;
use crate::particles::ParticleSet;
use crate::transfer::TransferFunction;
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
    let s = 0.01f32;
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
    Scene {
        name: "dam".into(),
        particles,
        camera: Camera {
            position: [1.75, 0.95, 1.45],
            target: [0.47, 0.17, 0.2],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 38.0,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// Two jets of different concentration arcing into a shared pool (about 60k
/// particles); the jets carry coarser particles (larger support) than the pool.
pub fn fountain(seed: u64) -> Scene {
    let s = 0.012f32;
    let pool_r = 0.45f32;
    let jet_r = 0.06f32;
    // Parabolic jets from nozzles on the pool's rim (x = -+0.5) arcing inward
    // over an apex at y = 0.55 and landing together in the pool's centre.
    let jet_distance = |p: [f32; 3], side: f32| -> f32 {
        let mut best = f32::INFINITY;
        for k in 0..=40 {
            let u = k as f32 / 40.0;
            let q = [side * 0.5 * (1.0 - u), 0.1 + 1.8 * u * (1.0 - u), 0.0];
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            best = best.min(d);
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
    Scene {
        name: "fountain".into(),
        particles,
        camera: Camera {
            position: [0.35, 0.95, 1.9],
            target: [0.0, 0.28, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// A T-shaped micro channel (about 50k particles): inflows of concentration 0
/// and 1 from left and right, mixing by diffusion along the outlet.
pub fn tsensor(seed: u64) -> Scene {
    let s = 0.0076f32;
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
            (p[0].abs() - 0.5 * w).max(0.0) * -1.0
        } else {
            -p[1]
        };
        let c = if travelled < 0.0 {
            if p[0] < 0.0 {
                0.0
            } else {
                1.0
            }
        } else {
            let width = (4.0 * diffusion * (travelled + 0.01)).sqrt();
            0.5 * (1.0 + erf(p[0] / width))
        };
        Some((c, h))
    });
    Scene {
        name: "tsensor".into(),
        particles,
        camera: Camera {
            position: [0.75, 0.45, 1.9],
            target: [0.0, -0.38, 0.05],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
        },
        transfer: TransferFunction::preset("coolwarm", [0.0, 1.0]).expect("built-in preset"),
        field: "concentration".into(),
    }
}

/// Abramowitz-Stegun 7.1.26 (|error| < 1.5e-7), enough for a scene's profile.
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.3275911 * x.abs());
    let y = 1.0
        - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
            + 0.254829592)
            * t
            * (-x * x).exp();
    y.copysign(x)
}

pub fn by_name(name: &str, seed: u64) -> Result<Scene> {
    match name {
        "dam" => Ok(dam(seed)),
        "fountain" => Ok(fountain(seed)),
        "tsensor" => Ok(tsensor(seed)),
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
