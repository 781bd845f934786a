//! The GPU SPH solver that drives the built-in scenes (issue 6): position-based
//! fluids (Macklin and Mueller 2013) with a concentration carried by the
//! particles and diffused between them (Cleary and Monaghan's SPH diffusion).
//!
//! Why PBF: its time step is limited by the flow speed only (a particle moves
//! at most a fraction of its support per step), not by an artificial speed of
//! sound ten times faster than the flow as in weakly compressible SPH. Each
//! step costs a fixed number of local Jacobi iterations (no global solve, no
//! workgroup waiting on another), and the corrections are bounded moves, so a
//! run stays stable for thousands of steps. What it costs: compression is only
//! as small as the iterations make it; each frame reports the largest.
//!
//! Each step is recorded into the caller's command buffer: emit (when due),
//! predict, the uniform grid of the basic raycaster rebuilt over the predicted
//! positions (neighbour search), `ITERATIONS` x (lambda, delta, apply),
//! velocity, viscosity (XSPH and diffusion), finalize. The solver writes the
//! very buffers (`GpuParticles`) that the octree build and the raycasters
//! read, so a frame (steps, tree, cast) is one submission with no host copy.
//!
//! Particle slots have a fixed capacity (the scene's particles plus what its
//! emitters emit over the planned steps); an empty slot (removed by a sink,
//! or not yet emitted) has support h = -1, which the bounds reduction, the
//! grid and the octree skip.
//!
//! Walls are analytic solids: a particle near one counts the share of its
//! kernel the solid covers as fluid at rest density (the half-space integral
//! of the Wendland kernel), is pushed by its own multiplier through the
//! kernel's integral over the wall plane, and is moved out of the solid to a
//! small gap after every move. The CPU twin (`CpuSim`) runs the same passes
//! with an all-pairs neighbour search; `tests/sph.rs` compares them.

use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::scan::{CountSource, Scan, ScanScratch};
use crate::gpu::types::{SphParams, SphSolid, SphStatus, SphZone};
use crate::gpu::{Buffer, ComputeStage, Context};
use crate::render::grid::{GridPipelines, UniformGrid};
use crate::ParticleSet;
use ash::vk;

/// Constraint iterations per step.
pub const ITERATIONS: u32 = 3;
/// Neighbour candidates one particle may visit in one pass (a cut loop is counted).
pub const NEIGHBOUR_BUDGET: u32 = 4096;
/// Pairs within this multiple of h_ij enter a step's neighbour lists
/// (glsl/sph/common.glsl NEIGHBOUR_MARGIN): the iterations move particles.
pub const NEIGHBOUR_MARGIN: f32 = 1.1;
/// Steps recorded per submission by [`Simulation::run`].
pub const STEPS_PER_SUBMIT: u32 = 25;
/// Relaxation of the constraint (eps) as a share of the lattice's sum of squared gradients.
const RELAXATION: f32 = 0.1;
/// Tensile correction k (Macklin and Mueller's 0.1), in units of the constraint.
const TENSILE_K: f32 = 0.1;
/// XSPH viscosity c.
const XSPH: f32 = 0.02;
/// Time step as a share of the smallest support a particle crosses at the scene's speed.
pub const CFL: f32 = 0.2;

/// A particle an emitter adds each time it fires.
#[derive(Clone, Copy, Debug)]
pub struct Spawn {
    pub position: [f32; 3],
    pub support: f32,
    pub velocity: [f32; 3],
    pub concentration: f32,
    pub mass: f32,
}

/// The physics of one scene: container, zones, emitters, constants.
/// `initial_velocity`, `masses`, `relaxation` and `tensile` follow from the
/// particles (the scenes fill them in from their lattice).
#[derive(Clone, Debug, Default)]
pub struct SimSetup {
    /// Lattice spacing of the fluid (m).
    pub spacing: f32,
    pub gravity: [f32; 3],
    pub rest_density: f32,
    /// Diffusion coefficient of the concentration (m^2/s).
    pub diffusion: f32,
    /// The flow's expected largest speed (m/s): sets the time step.
    pub reference_speed: f32,
    pub solids: Vec<SphSolid>,
    pub zones: Vec<SphZone>,
    /// A particle outside [lo, hi] is lost (removed and counted).
    pub domain: ([f32; 3], [f32; 3]),
    /// One layer of every emitter, added every `emit_every` steps.
    pub spawn: Vec<Spawn>,
    pub emit_every: u32,
    /// Time step (s).
    pub dt: f32,
    /// Initial velocity of each scene particle.
    pub initial_velocity: Vec<[f32; 3]>,
    /// Mass of each scene particle (calibrated so that the lattice is at rest density).
    pub masses: Vec<f32>,
    /// Relaxation eps and tensile strength, from the lattice's gradients.
    pub relaxation: f32,
    pub tensile: f32,
}

/// A solid box.
pub fn solid_box(lo: [f32; 3], hi: [f32; 3]) -> SphSolid {
    SphSolid {
        lo: [lo[0], lo[1], lo[2], 0.0],
        hi: [hi[0], hi[1], hi[2], 0.0],
    }
}

/// A solid ring of radii [r_in, r_out] around the vertical axis through (x, z), heights [y0, y1].
pub fn solid_ring(x: f32, z: f32, r_in: f32, r_out: f32, y0: f32, y1: f32) -> SphSolid {
    SphSolid {
        lo: [x, y0, z, 1.0],
        hi: [r_in, y1, r_out, 0.0],
    }
}

/// The half-space below `y` (or any axis) as a box reaching far out.
pub const FAR: f32 = 1.0e3;

/// An inflow zone: particles in [lo, hi] move at `velocity` and carry `concentration`.
pub fn inflow(lo: [f32; 3], hi: [f32; 3], velocity: [f32; 3], concentration: f32) -> SphZone {
    SphZone {
        lo: [lo[0], lo[1], lo[2], 0.0],
        hi: [hi[0], hi[1], hi[2], 0.0],
        velocity: [velocity[0], velocity[1], velocity[2], concentration],
    }
}

/// A sink: particles in [lo, hi] are removed.
pub fn sink(lo: [f32; 3], hi: [f32; 3]) -> SphZone {
    SphZone {
        lo: [lo[0], lo[1], lo[2], 1.0],
        hi: [hi[0], hi[1], hi[2], 0.0],
        velocity: [0.0, 0.0, 0.0, -1.0],
    }
}

/// Sums over a perfect cubic lattice of spacing `s` around one particle
/// (support h): (sum of W including itself, sum of |grad W|^2 over the others).
pub fn lattice_sums(s: f32, h: f32) -> (f64, f64) {
    let reach = (h / s).ceil() as i32 + 1;
    let (mut w, mut g2) = (0.0f64, 0.0f64);
    for k in -reach..=reach {
        for j in -reach..=reach {
            for i in -reach..=reach {
                let r = s as f64 * ((i * i + j * j + k * k) as f64).sqrt();
                if r < h as f64 {
                    w += sph_w(r as f32, h) as f64;
                    if r > 0.0 {
                        g2 += (sph_dw(r as f32, h) as f64).powi(2);
                    }
                }
            }
        }
    }
    (w, g2)
}

/// The mass that puts a lattice of spacing `s` (support `h`) at rest density,
/// and that lattice's sum of squared constraint gradients.
pub fn calibrated_mass(s: f32, h: f32, rest: f32) -> (f32, f32) {
    let (w, g2) = lattice_sums(s, h);
    let m = rest as f64 / w;
    (m as f32, ((m / rest as f64).powi(2) * g2) as f32)
}

impl SimSetup {
    /// The time step that keeps the scene's fastest particle within CFL x its
    /// smallest support per step.
    pub fn cfl_dt(min_support: f32, reference_speed: f32) -> f32 {
        CFL * min_support / reference_speed
    }

    /// Largest distance a particle may move in one step before the run stops:
    /// its support (it would leave the neighbour cells the grid was built for).
    pub fn max_move(&self, min_support: f32) -> f32 {
        min_support
    }

    /// Neighbour-list entries per particle: 1.5 x the lattice's neighbours
    /// within the margin at the largest support, in multiples of 8.
    pub fn max_neighbours(&self, max_support: f32) -> u32 {
        let r = NEIGHBOUR_MARGIN * max_support / self.spacing;
        let expected = 4.0 / 3.0 * std::f32::consts::PI * r * r * r;
        ((1.5 * expected / 8.0).ceil() as u32 * 8).max(16)
    }

    pub fn params(&self, min_support: f32, max_support: f32) -> SphParams {
        SphParams {
            gravity_dt: [self.gravity[0], self.gravity[1], self.gravity[2], self.dt],
            fluid: [self.rest_density, self.relaxation, XSPH, self.diffusion],
            limits: [
                self.max_move(min_support),
                0.25 * self.spacing,
                self.tensile,
                ITERATIONS as f32,
            ],
            counts: [
                self.solids.len() as u32,
                self.zones.len() as u32,
                NEIGHBOUR_BUDGET,
                self.max_neighbours(max_support),
            ],
            domain_lo: [self.domain.0[0], self.domain.0[1], self.domain.0[2], 0.0],
            domain_hi: [self.domain.1[0], self.domain.1[1], self.domain.1[2], 0.0],
        }
    }

    /// Eps and k for the lattice of spacing `s` and support `h`.
    pub fn constraint_constants(s: f32, h: f32, rest: f32) -> (f32, f32) {
        let (_, g) = calibrated_mass(s, h, rest);
        (RELAXATION * g, TENSILE_K / g)
    }
}

/// The solver's pipelines.
pub struct SphPipelines {
    predict: ComputeStage,
    neighbours: ComputeStage,
    lambda: ComputeStage,
    delta: ComputeStage,
    apply: ComputeStage,
    velocity: ComputeStage,
    viscosity: ComputeStage,
    finalize: ComputeStage,
    emit: ComputeStage,
    compact_flags: ComputeStage,
    compact_scatter: ComputeStage,
    scan: Scan,
    grid: GridPipelines,
}

impl SphPipelines {
    pub fn new(ctx: &Context) -> Result<Self> {
        let stage = |name: &str| ComputeStage::new(ctx, name, &[]);
        Ok(SphPipelines {
            predict: stage("sph/predict")?,
            neighbours: stage("sph/neighbours")?,
            lambda: stage("sph/lambda")?,
            delta: stage("sph/delta")?,
            apply: stage("sph/apply")?,
            velocity: stage("sph/velocity")?,
            viscosity: stage("sph/viscosity")?,
            finalize: stage("sph/finalize")?,
            emit: stage("sph/emit")?,
            compact_flags: stage("sph/compact_flags")?,
            compact_scatter: stage("sph/compact_scatter")?,
            scan: Scan::new(ctx)?,
            grid: GridPipelines::new(ctx)?,
        })
    }
}

/// Push constants of every pass (glsl/sph/common.glsl).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push {
    slots: u32,
    step: u32,
    last: u32,
    spawn: u32,
}

/// A running simulation: its particles on the GPU and the solver's state.
pub struct Simulation {
    /// What the octree build and the raycasters read; `count` is the slots in use.
    pub particles: GpuParticles,
    pub setup: SimSetup,
    pub capacity: u32,
    /// Steps taken.
    pub step: u32,
    params: Buffer,
    solids: Buffer,
    zones: Buffer,
    pred: Buffer,
    vel: Buffer,
    lambda_density: Buffer,
    delta: Buffer,
    value_rate: Buffer,
    vel_out: Buffer,
    pub status: Buffer,
    spawn_pos_h: Buffer,
    spawn_vel_value: Buffer,
    spawn_mass: Buffer,
    neighbour_list: Buffer,
    neighbour_count: Buffer,
    compact_offset: Buffer,
    compact_pos_h: Buffer,
    compact_vel: Buffer,
    compact_value: Buffer,
    compact_mass: Buffer,
    compact_volume: Buffer,
    compact_count: Buffer,
    compact_scratch: ScanScratch,
    grid: UniformGrid,
    min_support: f32,
    /// Particles removed (lost + sunk) as of the last status read, and as of the last compaction.
    removed_seen: Option<u32>,
    removed_compacted: u32,
    /// Emitter layers left out because every slot was in use.
    pub emissions_skipped: u32,
    emitted: u32,
}

/// Steps planned on the host (which emit, how many slots each uses).
pub struct StepPlan {
    /// Slots to compact first (live particles moved to the front), if any.
    compact: Option<u32>,
    steps: Vec<PlannedStep>,
}

struct PlannedStep {
    step: u32,
    /// Slots in use before the step's emission.
    slots: u32,
    spawn: u32,
}

/// What one frame's status readback says.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StepReport {
    /// Particles alive (slots in use minus removed).
    pub particles: u32,
    pub lost: u32,
    pub sunk: u32,
    pub emitted: u32,
    pub neighbour_loops_cut: u32,
    /// Emitter layers left out because the buffers were full.
    pub emissions_skipped: u32,
    pub max_speed: f32,
    /// Largest rho / rho0 - 1 after a step's constraint iterations, since the last reset.
    pub max_compression: f32,
    /// Its mean over the particles after the latest step.
    pub mean_compression: f32,
}

impl Simulation {
    /// Uploads `set` (its positions, supports and `concentration`) with the
    /// setup's velocities and masses, and sizes every buffer for
    /// `planned_steps` (the emitters' output over them included).
    pub fn new(
        ctx: &Context,
        set: &ParticleSet,
        setup: SimSetup,
        planned_steps: u32,
    ) -> Result<Self> {
        set.validate()?;
        let n0 = set.len();
        if setup.initial_velocity.len() != n0 || setup.masses.len() != n0 {
            return Err(Error::Invalid(format!(
                "simulation setup has {} velocities and {} masses for {n0} particles",
                setup.initial_velocity.len(),
                setup.masses.len()
            )));
        }
        let concentration = set.field("concentration").ok_or_else(|| {
            Error::Invalid("a simulated set needs a 'concentration' field".into())
        })?;
        let events = planned_steps.checked_div(setup.emit_every).unwrap_or(0) as u64;
        // Room for what the emitters add over the run, at most the scene's
        // count again (or 8 layers): frames compact removed particles away.
        let emission = events * setup.spawn.len() as u64;
        let headroom = (n0 as u64).max(8 * setup.spawn.len() as u64);
        let capacity64 = n0 as u64 + emission.min(headroom);
        if capacity64 > 50_000_000 {
            return Err(Error::Invalid(format!(
                "{planned_steps} steps would emit {capacity64} particles; simulate fewer steps"
            )));
        }
        let capacity = capacity64.max(1) as u32;
        let cap = capacity as usize;
        let mut pos_h = vec![[0.0f32, 0.0, 0.0, -1.0]; cap];
        let mut vel = vec![[0.0f32; 4]; cap];
        let mut value = vec![0.0f32; cap];
        let mut mass = vec![0.0f32; cap];
        let mut volume = vec![0.0f32; cap];
        for i in 0..n0 {
            let p = set.positions[i];
            pos_h[i] = [p[0], p[1], p[2], set.support[i]];
            let v = setup.initial_velocity[i];
            vel[i] = [v[0], v[1], v[2], 0.0];
            value[i] = concentration[i];
            mass[i] = setup.masses[i];
            volume[i] = mass[i] / setup.rest_density;
        }
        let min_support = set
            .support
            .iter()
            .chain(setup.spawn.iter().map(|s| &s.support))
            .fold(f32::INFINITY, |a, b| a.min(*b));
        let max_support = set
            .support
            .iter()
            .chain(setup.spawn.iter().map(|s| &s.support))
            .fold(0.0f32, |a, b| a.max(*b));
        let params = setup.params(min_support, max_support);
        let b = |name: &str, data: &[u8]| ctx.upload_buffer(&format!("sph {name}"), data);
        let s = |name: &str, bytes: u64| ctx.storage_buffer(&format!("sph {name}"), bytes.max(16));
        let spawn_pos_h: Vec<[f32; 4]> = setup
            .spawn
            .iter()
            .map(|p| [p.position[0], p.position[1], p.position[2], p.support])
            .collect();
        let spawn_vel_value: Vec<[f32; 4]> = setup
            .spawn
            .iter()
            .map(|p| [p.velocity[0], p.velocity[1], p.velocity[2], p.concentration])
            .collect();
        let spawn_mass: Vec<f32> = setup.spawn.iter().map(|p| p.mass).collect();
        let pad = |v: Vec<u8>| if v.is_empty() { vec![0u8; 16] } else { v };
        // The grid's table holds every cell of the domain: dense addressing.
        let (lo, hi) = setup.domain;
        let cells: f64 = (0..3)
            .map(|a| {
                ((hi[a] - lo[a]) as f64 / max_support as f64)
                    .ceil()
                    .max(1.0)
            })
            .product();
        let min_table = cells.min((1u64 << 26) as f64) as u32;
        let n = cap as u64;
        let sim = Simulation {
            particles: GpuParticles::new(
                n0 as u32,
                ctx.upload_buffer("sph particles pos_h", bytemuck::cast_slice(&pos_h))?,
                ctx.upload_buffer("sph particles concentration", bytemuck::cast_slice(&value))?,
                ctx.upload_buffer("sph particles volume", bytemuck::cast_slice(&volume))?,
                ctx.upload_buffer("sph particles mass", bytemuck::cast_slice(&mass))?,
            )?,
            capacity,
            step: 0,
            params: b("params", bytemuck::bytes_of(&params))?,
            solids: b("solids", &pad(bytemuck::cast_slice(&setup.solids).to_vec()))?,
            zones: b("zones", &pad(bytemuck::cast_slice(&setup.zones).to_vec()))?,
            pred: s("predicted", n * 16)?,
            vel: b("velocity", bytemuck::cast_slice(&vel))?,
            lambda_density: s("lambda density", n * 8)?,
            delta: s("delta", n * 16)?,
            value_rate: s("concentration rate", n * 4)?,
            vel_out: s("velocity out", n * 16)?,
            status: b("status", bytemuck::bytes_of(&fresh_status()))?,
            spawn_pos_h: b(
                "spawn pos_h",
                &pad(bytemuck::cast_slice(&spawn_pos_h).to_vec()),
            )?,
            spawn_vel_value: b(
                "spawn velocity",
                &pad(bytemuck::cast_slice(&spawn_vel_value).to_vec()),
            )?,
            spawn_mass: b(
                "spawn mass",
                &pad(bytemuck::cast_slice(&spawn_mass).to_vec()),
            )?,
            neighbour_list: s("neighbour list", n * params.counts[3] as u64 * 4)?,
            neighbour_count: s("neighbour count", n * 4)?,
            compact_offset: s("compaction offsets", n * 4)?,
            compact_pos_h: s("compaction pos_h", n * 16)?,
            compact_vel: s("compaction velocity", n * 16)?,
            compact_value: s("compaction concentration", n * 4)?,
            compact_mass: s("compaction mass", n * 4)?,
            compact_volume: s("compaction volume", n * 4)?,
            compact_count: s("compaction count", 16)?,
            compact_scratch: ScanScratch::new(ctx, "sph compaction", capacity)?,
            grid: UniformGrid::with_table(ctx, capacity, min_table)?,
            min_support,
            removed_seen: Some(0),
            removed_compacted: 0,
            emissions_skipped: 0,
            emitted: 0,
            setup,
        };
        Ok(sim)
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.step as f64 * self.setup.dt as f64
    }

    /// GPU memory the solver holds (particles, state, grid).
    pub fn bytes(&self) -> u64 {
        self.particles.bytes()
            + [
                &self.pred,
                &self.vel,
                &self.lambda_density,
                &self.delta,
                &self.value_rate,
                &self.vel_out,
                &self.neighbour_list,
                &self.neighbour_count,
                &self.compact_offset,
                &self.compact_pos_h,
                &self.compact_vel,
                &self.compact_value,
                &self.compact_mass,
                &self.compact_volume,
            ]
            .iter()
            .map(|b| b.size())
            .sum::<u64>()
            + self.grid.bytes()
    }

    fn buffers(&self) -> [&Buffer; 29] {
        [
            &self.params,
            &self.solids,
            &self.zones,
            &self.particles.pos_h,
            &self.pred,
            &self.vel,
            &self.lambda_density,
            &self.delta,
            &self.particles.value,
            &self.value_rate,
            &self.particles.volume,
            &self.particles.mass,
            &self.status,
            &self.grid.params,
            &self.grid.cell_start,
            &self.grid.cell_end,
            &self.grid.order,
            &self.spawn_pos_h,
            &self.spawn_vel_value,
            &self.spawn_mass,
            &self.vel_out,
            &self.neighbour_list,
            &self.neighbour_count,
            &self.compact_offset,
            &self.compact_pos_h,
            &self.compact_vel,
            &self.compact_value,
            &self.compact_mass,
            &self.compact_volume,
        ]
    }

    /// Whether step `step` (1-based) begins with an emission, given `slots` in use.
    fn emits_at(&self, step: u32, slots: u32) -> bool {
        self.setup.emit_every > 0
            && !self.setup.spawn.is_empty()
            && step % self.setup.emit_every == 0
            && slots as usize + self.setup.spawn.len() <= self.capacity as usize
    }

    /// Plans the next `steps` steps and advances the host's view of the run
    /// (step counter, slots in use) as if they had run: the plan is then
    /// recorded with [`record_plan`](Self::record_plan) while the particle
    /// buffers are borrowed for the same frame's build and cast.
    pub fn plan_steps(&mut self, steps: u32) -> StepPlan {
        let mut plan = StepPlan {
            compact: None,
            steps: Vec::new(),
        };
        // Compact when a tenth of the slots are holes, or the emitters would
        // run out of slots; only with a fresh status (the holes are known).
        if let Some(removed) = self.removed_seen.take() {
            let holes = removed - self.removed_compacted;
            let slots = self.particles.count;
            let layers = steps
                .checked_div(self.setup.emit_every)
                .map_or(0, |layers| layers + 1);
            let wanted = slots as u64 + layers as u64 * self.setup.spawn.len() as u64;
            if holes > 0 && (10 * holes as u64 > slots as u64 || wanted > self.capacity as u64) {
                plan.compact = Some(slots);
                self.particles.count = slots - holes;
                self.removed_compacted = removed;
            }
        }
        for _ in 0..steps {
            let step = self.step + 1;
            let slots = self.particles.count;
            let due = self.setup.emit_every > 0
                && !self.setup.spawn.is_empty()
                && step % self.setup.emit_every == 0;
            let spawn = if self.emits_at(step, slots) {
                self.emitted += self.setup.spawn.len() as u32;
                self.setup.spawn.len() as u32
            } else {
                if due {
                    self.emissions_skipped += 1;
                }
                0
            };
            plan.steps.push(PlannedStep { step, slots, spawn });
            self.particles.count += spawn;
            self.step = step;
        }
        plan
    }

    /// Records `steps` steps into `cmd` (a barrier follows each pass).
    pub fn record_steps(
        &mut self,
        ctx: &Context,
        pipes: &SphPipelines,
        cmd: vk::CommandBuffer,
        steps: u32,
    ) {
        let plan = self.plan_steps(steps);
        self.record_plan(ctx, pipes, cmd, &plan);
    }

    /// Records planned steps into `cmd`.
    pub fn record_plan(
        &self,
        ctx: &Context,
        pipes: &SphPipelines,
        cmd: vk::CommandBuffer,
        plan: &StepPlan,
    ) {
        if let Some(slots) = plan.compact {
            self.record_compaction(ctx, pipes, cmd, slots, self.particles_before(plan));
        }
        for planned in &plan.steps {
            self.record_step(ctx, pipes, cmd, planned);
        }
    }

    /// Live particles after the plan's compaction (before its first emission).
    fn particles_before(&self, plan: &StepPlan) -> u32 {
        plan.steps
            .first()
            .map(|s| s.slots)
            .unwrap_or(self.particles.count)
    }

    /// Moves the live particles among `slots` slots to the front, in order
    /// (flags, exclusive scan, scatter, copy back); `live` of them remain.
    fn record_compaction(
        &self,
        ctx: &Context,
        pipes: &SphPipelines,
        cmd: vk::CommandBuffer,
        slots: u32,
        live: u32,
    ) {
        let bufs = self.buffers();
        let push = Push {
            slots,
            step: self.step,
            last: 0,
            spawn: 0,
        };
        let groups = [pipes.compact_flags.groups_for(slots), 1, 1];
        ctx.cmd_write_u32(cmd, &self.compact_count, 0, &[slots]);
        ctx.compute_barrier(cmd);
        pipes
            .compact_flags
            .dispatch(cmd, &bufs, bytemuck::bytes_of(&push), groups);
        ctx.compute_barrier(cmd);
        pipes.scan.record(
            ctx,
            cmd,
            &self.compact_offset,
            CountSource {
                buffer: &self.compact_count,
                index: 0,
            },
            &self.compact_scratch,
        );
        ctx.compute_barrier(cmd);
        pipes
            .compact_scatter
            .dispatch(cmd, &bufs, bytemuck::bytes_of(&push), groups);
        ctx.compute_barrier(cmd);
        let n = live as u64;
        ctx.cmd_copy(cmd, &self.compact_pos_h, &self.particles.pos_h, n * 16);
        ctx.cmd_copy(cmd, &self.compact_vel, &self.vel, n * 16);
        ctx.cmd_copy(cmd, &self.compact_value, &self.particles.value, n * 4);
        ctx.cmd_copy(cmd, &self.compact_mass, &self.particles.mass, n * 4);
        ctx.cmd_copy(cmd, &self.compact_volume, &self.particles.volume, n * 4);
        ctx.compute_barrier(cmd);
    }

    fn record_step(
        &self,
        ctx: &Context,
        pipes: &SphPipelines,
        cmd: vk::CommandBuffer,
        planned: &PlannedStep,
    ) {
        let step = planned.step;
        let bufs = self.buffers();
        if planned.spawn > 0 {
            let push = Push {
                slots: planned.slots,
                step,
                last: 0,
                spawn: planned.spawn,
            };
            pipes.emit.dispatch(
                cmd,
                &bufs,
                bytemuck::bytes_of(&push),
                [pipes.emit.groups_for(planned.spawn), 1, 1],
            );
            ctx.compute_barrier(cmd);
        }
        let slots = planned.slots + planned.spawn;
        let groups = [pipes.predict.groups_for(slots), 1, 1];
        let push = |last: u32| Push {
            slots,
            step,
            last,
            spawn: 0,
        };
        let pass = |stage: &ComputeStage, last: u32| {
            stage.dispatch(cmd, &bufs, bytemuck::bytes_of(&push(last)), groups);
            ctx.compute_barrier(cmd);
        };
        pass(&pipes.predict, 0);
        pipes.grid.record_on(
            ctx,
            cmd,
            [&self.pred, &self.particles.value, &self.particles.volume],
            slots,
            &self.grid,
        );
        pass(&pipes.neighbours, 0);
        // The mean compression is summed afresh in each step's last iteration.
        ctx.cmd_write_u32(cmd, &self.status, 7, &[0]);
        ctx.compute_barrier(cmd);
        for it in 0..ITERATIONS {
            let last = u32::from(it + 1 == ITERATIONS);
            pass(&pipes.lambda, last);
            pass(&pipes.delta, 0);
            pass(&pipes.apply, 0);
        }
        pass(&pipes.velocity, 0);
        pass(&pipes.viscosity, 0);
        pass(&pipes.finalize, 0);
    }

    /// Records a reset of the per-frame maxima (speed, compression).
    pub fn record_reset_maxima(&self, ctx: &Context, cmd: vk::CommandBuffer) {
        ctx.cmd_write_u32(cmd, &self.status, 8, &[0, 0, 0, 0]);
        ctx.compute_barrier(cmd);
    }

    pub fn read_status(&self, ctx: &Context) -> Result<SphStatus> {
        Ok(ctx.read_pod::<SphStatus>(&self.status, 1)?[0])
    }

    /// The status as a report, or the error that stops the run.
    pub fn report(&mut self, ctx: &Context) -> Result<StepReport> {
        let s = self.read_status(ctx)?;
        let max_speed = f32::from_bits(s.maxima[0]);
        if s.bad[0] != u32::MAX {
            let mut what = Vec::new();
            if s.bad[1] & 1 != 0 {
                what.push("a non-finite position, velocity or concentration".to_string());
            }
            if s.bad[1] & 2 != 0 {
                what.push(format!(
                    "a particle faster than {:.3} m/s (it would cross its support {:.4} m in one step of {:.3e} s)",
                    self.setup.max_move(self.min_support) / self.setup.dt,
                    self.setup.max_move(self.min_support),
                    self.setup.dt
                ));
            }
            return Err(Error::Unsupported(format!(
                "the simulation became unstable at step {}: {}; the frames before it are written. Use a smaller --dt",
                s.bad[0],
                what.join(" and ")
            )));
        }
        let removed = s.removed[0] + s.removed[1];
        self.removed_seen = Some(removed);
        let emitted = self.emitted;
        let particles = self.particles.count - (removed - self.removed_compacted);
        Ok(StepReport {
            emissions_skipped: self.emissions_skipped,
            mean_compression: s.removed[3] as f32 * 1e-5 / particles.max(1) as f32,
            particles,
            lost: s.removed[0],
            sunk: s.removed[1],
            emitted,
            neighbour_loops_cut: s.removed[2],
            max_speed,
            max_compression: f32::from_bits(s.maxima[1]),
        })
    }

    /// Runs `steps` steps in submissions of [`STEPS_PER_SUBMIT`], checking the
    /// status after each.
    pub fn run(&mut self, ctx: &Context, pipes: &SphPipelines, steps: u32) -> Result<StepReport> {
        let mut left = steps;
        let mut report = self.report(ctx)?;
        while left > 0 {
            let now = left.min(STEPS_PER_SUBMIT);
            ctx.submit_and_wait("sph steps", |cmd| {
                self.record_steps(ctx, pipes, cmd, now);
                Ok(())
            })?;
            left -= now;
            report = self.report(ctx)?;
        }
        Ok(report)
    }

    /// The live particles read back (once, not per frame): positions,
    /// supports and the fields concentration, mass, density, speed.
    pub fn read_particles(&self, ctx: &Context) -> Result<ParticleSet> {
        let n = self.particles.count as usize;
        let pos_h = ctx.read_pod::<[f32; 4]>(&self.particles.pos_h, n)?;
        let value = ctx.read_pod::<f32>(&self.particles.value, n)?;
        let mass = ctx.read_pod::<f32>(&self.particles.mass, n)?;
        let volume = ctx.read_pod::<f32>(&self.particles.volume, n)?;
        let vel = ctx.read_pod::<[f32; 4]>(&self.vel, n)?;
        let mut set = ParticleSet::default();
        let (mut c, mut m, mut rho, mut speed) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            if pos_h[i][3] > 0.0 {
                set.positions.push([pos_h[i][0], pos_h[i][1], pos_h[i][2]]);
                set.support.push(pos_h[i][3]);
                c.push(value[i]);
                m.push(mass[i]);
                rho.push(if volume[i] > 0.0 {
                    mass[i] / volume[i]
                } else {
                    self.setup.rest_density
                });
                let v = vel[i];
                speed.push((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            }
        }
        set.fields.push(("concentration".into(), c));
        set.fields.push(("mass".into(), m));
        set.fields.push(("density".into(), rho));
        set.fields.push(("speed".into(), speed));
        Ok(set)
    }

    /// Writes NaN into one particle's velocity (tests of the stop on a bad step).
    pub fn poison_velocity(&self, ctx: &Context, particle: u32) -> Result<()> {
        ctx.write_buffer(
            &self.vel,
            particle as u64 * 16,
            bytemuck::cast_slice(&[f32::NAN, 0.0, 0.0, 0.0]),
        )
    }
}

fn fresh_status() -> SphStatus {
    SphStatus {
        bad: [u32::MAX, 0, 0, 0],
        ..Default::default()
    }
}

// ---- CPU twin (f32, the same passes with an all-pairs neighbour search) ----

pub fn sph_w(r: f32, h: f32) -> f32 {
    let q = r / h;
    let t = (1.0 - q).max(0.0);
    let t2 = t * t;
    21.0 / (2.0 * std::f32::consts::PI * h * h * h) * t2 * t2 * (1.0 + 4.0 * q)
}

pub fn sph_dw(r: f32, h: f32) -> f32 {
    let q = r / h;
    let t = (1.0 - q).max(0.0);
    -210.0 / (std::f32::consts::PI * h * h * h * h) * q * t * t * t
}

/// CPU twin of `wall_kernel` (glsl/sph/common.glsl).
pub fn wall_kernel(d: f32, h: f32) -> [f32; 2] {
    let u = (1.0 - d.max(0.0) / h).clamp(0.0, 1.0);
    let u2 = u * u;
    let u5 = u2 * u2 * u;
    let u6 = u5 * u;
    [
        u6 * (3.5 - 4.5 * u + 1.5 * u2),
        21.0 / h * (u5 - 1.5 * u6 + 4.0 / 7.0 * u6 * u),
    ]
}

fn rect_distance(lo: [f32; 2], hi: [f32; 2], p: [f32; 2]) -> (f32, [f32; 2]) {
    let v = [
        (p[0] - lo[0]).min(0.0) + (p[0] - hi[0]).max(0.0),
        (p[1] - lo[1]).min(0.0) + (p[1] - hi[1]).max(0.0),
    ];
    let len = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if len > 0.0 {
        return (len, [v[0] / len, v[1] / len]);
    }
    let cands = [
        (p[0] - lo[0], [-1.0, 0.0]),
        (hi[0] - p[0], [1.0, 0.0]),
        (p[1] - lo[1], [0.0, -1.0]),
        (hi[1] - p[1], [0.0, 1.0]),
    ];
    let mut best = cands[0];
    for c in &cands[1..] {
        if c.0 < best.0 {
            best = *c;
        }
    }
    (-best.0, best.1)
}

fn box_distance(lo: [f32; 3], hi: [f32; 3], p: [f32; 3]) -> (f32, [f32; 3]) {
    let v: [f32; 3] = std::array::from_fn(|a| (p[a] - lo[a]).min(0.0) + (p[a] - hi[a]).max(0.0));
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if len > 0.0 {
        return (len, [v[0] / len, v[1] / len, v[2] / len]);
    }
    let mut best = (p[0] - lo[0], [-1.0, 0.0, 0.0]);
    let cands = [
        (hi[0] - p[0], [1.0, 0.0, 0.0]),
        (p[1] - lo[1], [0.0, -1.0, 0.0]),
        (hi[1] - p[1], [0.0, 1.0, 0.0]),
        (p[2] - lo[2], [0.0, 0.0, -1.0]),
        (hi[2] - p[2], [0.0, 0.0, 1.0]),
    ];
    for c in cands {
        if c.0 < best.0 {
            best = c;
        }
    }
    (-best.0, best.1)
}

/// CPU twin of `solid_distance`: signed distance and the normal out of the solid.
pub fn solid_distance(s: &SphSolid, p: [f32; 3]) -> (f32, [f32; 3]) {
    if s.lo[3] < 0.5 {
        return box_distance([s.lo[0], s.lo[1], s.lo[2]], [s.hi[0], s.hi[1], s.hi[2]], p);
    }
    let rel = [p[0] - s.lo[0], p[2] - s.lo[2]];
    let rho = (rel[0] * rel[0] + rel[1] * rel[1]).sqrt();
    let radial = if rho > 0.0 {
        [rel[0] / rho, rel[1] / rho]
    } else {
        [1.0, 0.0]
    };
    let (d, n2) = rect_distance([s.hi[0], s.lo[1]], [s.hi[2], s.hi[1]], [rho, p[1]]);
    (d, [n2[0] * radial[0], n2[1], n2[0] * radial[1]])
}

fn in_box(p: [f32; 3], lo: &[f32; 4], hi: &[f32; 4]) -> bool {
    (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a])
}

/// The CPU twin's state: the GPU buffers, one vector each.
#[derive(Clone, Debug)]
pub struct CpuSim {
    pub params: SphParams,
    pub solids: Vec<SphSolid>,
    pub zones: Vec<SphZone>,
    pub pos_h: Vec<[f32; 4]>,
    pub pred: Vec<[f32; 4]>,
    pub vel: Vec<[f32; 3]>,
    pub lambda_density: Vec<[f32; 2]>,
    pub value: Vec<f32>,
    pub mass: Vec<f32>,
    pub volume: Vec<f32>,
    pub bad_step: Option<u32>,
    pub lost: u32,
    pub sunk: u32,
    /// Each particle's neighbours of the current step (all pairs within the margin).
    pub lists: Vec<Vec<u32>>,
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn xyz(p: [f32; 4]) -> [f32; 3] {
    [p[0], p[1], p[2]]
}

impl CpuSim {
    /// The twin of [`Simulation::new`] for a set without emitters.
    pub fn new(set: &ParticleSet, setup: &SimSetup) -> Self {
        let min_support = set.support.iter().fold(f32::INFINITY, |a, b| a.min(*b));
        let max_support = set.support.iter().fold(0.0f32, |a, b| a.max(*b));
        let conc = set
            .field("concentration")
            .map(|c| c.to_vec())
            .unwrap_or_else(|| vec![0.0; set.len()]);
        CpuSim {
            params: setup.params(min_support, max_support),
            solids: setup.solids.clone(),
            zones: setup.zones.clone(),
            pos_h: set
                .positions
                .iter()
                .zip(&set.support)
                .map(|(p, h)| [p[0], p[1], p[2], *h])
                .collect(),
            pred: vec![[0.0; 4]; set.len()],
            vel: setup.initial_velocity.clone(),
            lambda_density: vec![[0.0, setup.rest_density]; set.len()],
            value: conc,
            mass: setup.masses.clone(),
            volume: setup
                .masses
                .iter()
                .map(|m| m / setup.rest_density)
                .collect(),
            bad_step: None,
            lost: 0,
            sunk: 0,
            lists: vec![Vec::new(); set.len()],
        }
    }

    fn keep_out_of_solids(&self, mut x: [f32; 3]) -> [f32; 3] {
        let gap = self.params.limits[1];
        for s in &self.solids {
            let (d, n) = solid_distance(s, x);
            if d < gap {
                x = add(x, scale(n, gap - d));
            }
        }
        x
    }

    fn inflow_zone(&self, p: [f32; 3]) -> Option<&SphZone> {
        self.zones
            .iter()
            .find(|z| z.lo[3] < 0.5 && in_box(p, &z.lo, &z.hi))
    }

    fn in_sink(&self, p: [f32; 3]) -> bool {
        self.zones
            .iter()
            .any(|z| z.lo[3] > 0.5 && in_box(p, &z.lo, &z.hi))
    }

    fn live(&self, i: usize) -> bool {
        self.pred[i][3] > 0.0
    }

    /// CPU twin of sph/neighbours.comp: every other live particle within
    /// the margin x h_ij of the predicted position (all pairs, in index order).
    pub fn neighbours_cpu(&mut self) {
        let max = self.params.counts[3] as usize;
        for i in 0..self.pred.len() {
            let mut list = Vec::new();
            let xi = self.pred[i];
            if xi[3] > 0.0 {
                for (j, xj) in self.pred.iter().enumerate() {
                    if j == i || !(xj[3] > 0.0) {
                        continue;
                    }
                    let r = sub(xyz(xi), xyz(*xj));
                    let h = NEIGHBOUR_MARGIN * 0.5 * (xi[3] + xj[3]);
                    if dot(r, r) < h * h && list.len() < max {
                        list.push(j as u32);
                    }
                }
            }
            self.lists[i] = list;
        }
    }

    /// Calls `f(j, r, h_ij, d)` for every j of i's list with |x_i - x_j| < h_ij.
    fn neighbours(&self, i: usize, mut f: impl FnMut(usize, [f32; 3], f32, f32)) {
        let xi = self.pred[i];
        for &j in &self.lists[i] {
            let j = j as usize;
            let xj = self.pred[j];
            let r = sub(xyz(xi), xyz(xj));
            let h = 0.5 * (xi[3] + xj[3]);
            let d2 = dot(r, r);
            if d2 < h * h {
                f(j, r, h, d2.sqrt());
            }
        }
    }

    /// CPU twin of sph/predict.comp.
    pub fn predict(&mut self, step: u32) {
        let dt = self.params.gravity_dt[3];
        let g = [
            self.params.gravity_dt[0],
            self.params.gravity_dt[1],
            self.params.gravity_dt[2],
        ];
        for i in 0..self.pos_h.len() {
            let p = self.pos_h[i];
            if !(p[3] > 0.0) {
                self.pred[i] = p;
                continue;
            }
            let v = match self.inflow_zone(xyz(p)) {
                Some(z) => [z.velocity[0], z.velocity[1], z.velocity[2]],
                None => add(self.vel[i], scale(g, dt)),
            };
            let x = add(xyz(p), scale(v, dt));
            if !x.iter().all(|a| a.is_finite()) {
                self.bad_step.get_or_insert(step);
                self.pos_h[i] = [0.0, 0.0, 0.0, -1.0];
                self.pred[i] = self.pos_h[i];
                continue;
            }
            self.vel[i] = v;
            let x = self.keep_out_of_solids(x);
            self.pred[i] = [x[0], x[1], x[2], p[3]];
        }
    }

    /// CPU twin of sph/lambda.comp.
    pub fn lambda(&mut self) -> f32 {
        let rest = self.params.fluid[0];
        let mut out = self.lambda_density.clone();
        let mut worst = 0.0f32;
        for i in 0..self.pred.len() {
            if !self.live(i) {
                continue;
            }
            let (mut rho, mut grad_i, mut sum_sq) = (
                self.mass[i] * sph_w(0.0, self.pred[i][3]),
                [0.0f32; 3],
                0.0f32,
            );
            self.neighbours(i, |j, r, h, d| {
                rho += self.mass[j] * sph_w(d, h);
                if d > 0.0 {
                    let g = scale(r, self.mass[j] / rest * sph_dw(d, h) / d);
                    grad_i = add(grad_i, g);
                    sum_sq += dot(g, g);
                }
            });
            let xi = self.pred[i];
            for s in &self.solids {
                let (d, n) = solid_distance(s, xyz(xi));
                if d < xi[3] {
                    let wk = wall_kernel(d, xi[3]);
                    rho += rest * wk[0];
                    grad_i = sub(grad_i, scale(n, wk[1]));
                }
            }
            let c = (rho / rest - 1.0).max(0.0);
            worst = worst.max(c);
            sum_sq += dot(grad_i, grad_i);
            out[i] = [-c / (sum_sq + self.params.fluid[1]), rho];
        }
        self.lambda_density = out;
        worst
    }

    /// CPU twin of sph/delta.comp and sph/apply.comp.
    pub fn delta_apply(&mut self) {
        let rest = self.params.fluid[0];
        let mut delta = vec![[0.0f32; 3]; self.pred.len()];
        for (i, dp_out) in delta.iter_mut().enumerate() {
            if !self.live(i) || self.inflow_zone(xyz(self.pos_h[i])).is_some() {
                continue;
            }
            let lambda_i = self.lambda_density[i][0];
            let mut dp = [0.0f32; 3];
            self.neighbours(i, |j, r, h, d| {
                if d > 0.0 {
                    let ratio = sph_w(d, h) / sph_w(0.2 * h, h);
                    let corr = -self.params.limits[2] * ratio.powi(4);
                    let s = self.mass[j] / rest
                        * (lambda_i + self.lambda_density[j][0] + corr)
                        * sph_dw(d, h)
                        / d;
                    dp = add(dp, scale(r, s));
                }
            });
            let xi = self.pred[i];
            for s in &self.solids {
                let (d, n) = solid_distance(s, xyz(xi));
                if d < xi[3] {
                    dp = sub(dp, scale(n, lambda_i * wall_kernel(d, xi[3])[1]));
                }
            }
            *dp_out = dp;
        }
        for (i, dp) in delta.iter().enumerate() {
            if self.live(i) {
                let x = self.keep_out_of_solids(add(xyz(self.pred[i]), *dp));
                self.pred[i] = [x[0], x[1], x[2], self.pred[i][3]];
            }
        }
    }

    /// CPU twin of sph/velocity.comp, sph/viscosity.comp and sph/finalize.comp.
    pub fn velocity_viscosity_finalize(&mut self, step: u32) {
        let dt = self.params.gravity_dt[3];
        for i in 0..self.pred.len() {
            if self.live(i) && self.inflow_zone(xyz(self.pos_h[i])).is_none() {
                self.vel[i] = scale(sub(xyz(self.pred[i]), xyz(self.pos_h[i])), 1.0 / dt);
            }
        }
        let diffusion = self.params.fluid[3];
        let mut vel_out = self.vel.clone();
        let mut rate = vec![0.0f32; self.pred.len()];
        for i in 0..self.pred.len() {
            if !self.live(i) {
                continue;
            }
            let (vi, ci) = (self.vel[i], self.value[i]);
            let (mut dv, mut r_sum) = ([0.0f32; 3], 0.0f32);
            self.neighbours(i, |j, _r, h, d| {
                if j != i {
                    let vj = self.mass[j] / self.lambda_density[j][1];
                    dv = add(dv, scale(sub(self.vel[j], vi), vj * sph_w(d, h)));
                    r_sum += vj * 2.0 * diffusion * (ci - self.value[j]) * d * sph_dw(d, h)
                        / (d * d + 0.0025 * h * h);
                }
            });
            if self.inflow_zone(xyz(self.pos_h[i])).is_none() {
                vel_out[i] = add(vi, scale(dv, self.params.fluid[2]));
            }
            rate[i] = r_sum;
        }
        for i in 0..self.pred.len() {
            if !self.live(i) {
                continue;
            }
            let x = xyz(self.pred[i]);
            let v = vel_out[i];
            let mut c = self.value[i] + dt * rate[i];
            if let Some(z) = self.inflow_zone(x) {
                if z.velocity[3] >= 0.0 {
                    c = z.velocity[3];
                }
            }
            let finite = x.iter().chain(v.iter()).all(|a| a.is_finite()) && c.is_finite();
            let too_fast = dot(v, v).sqrt() * dt > self.params.limits[0];
            let mut remove = false;
            if !finite || too_fast {
                self.bad_step.get_or_insert(step);
                remove = true;
            } else if self.in_sink(x) {
                self.sunk += 1;
                remove = true;
            } else if !in_box(x, &self.params.domain_lo, &self.params.domain_hi) {
                self.lost += 1;
                remove = true;
            }
            if remove {
                self.pos_h[i][3] = -1.0;
                self.pred[i][3] = -1.0;
            } else {
                self.pos_h[i] = self.pred[i];
                self.vel[i] = v;
                self.value[i] = c;
                let rho = self.lambda_density[i][1];
                self.volume[i] = if rho > 0.0 {
                    self.mass[i] / rho
                } else {
                    self.mass[i] / self.params.fluid[0]
                };
            }
        }
    }

    /// One whole step (the twin of `Simulation::record_step` without emitters);
    /// returns the largest compression of the last iteration.
    pub fn step(&mut self, step: u32) -> f32 {
        self.predict(step);
        self.neighbours_cpu();
        let mut worst = 0.0;
        for _ in 0..ITERATIONS {
            worst = self.lambda();
            self.delta_apply();
        }
        self.velocity_viscosity_finalize(step);
        worst
    }
}
