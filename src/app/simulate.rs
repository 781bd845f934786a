//! `topocast simulate`: a built-in scene run by the GPU solver, rendered every
//! K steps. A frame is one submission: the K steps (`crate::sim::sph`), the octree
//! build (tc) or the grid build (basic) over the buffers the solver wrote, and
//! the cast, timed by GPU timestamps. Only the image (and, when asked, the
//! particles) come back to the host. `advance` runs a scene to a time for the
//! other commands' `--time T`.

use crate::error::{Error, Result};
use crate::gpu::{Context, GpuTimer};
use crate::octree::{self, Octree};
use crate::render::basic::{BasicRenderer, BasicTarget};
use crate::render::grid::UniformGrid;
use crate::render::tc::{lod_cannot_engage, SlabShape, TcRenderer, TcSwitches, TcTarget};
use crate::render::{Edge, Image, Method, RenderSettings};
use crate::sim::scenes::{self, Scene};
use crate::sim::sph::{Simulation, SphPipelines, StepReport};
use crate::ParticleSet;
use std::path::{Path, PathBuf};

/// What `simulate` runs.
#[derive(Clone, Debug)]
pub struct SimulateOptions {
    pub scene: String,
    pub seed: u64,
    /// Lattice spacing as a multiple of the scene's (fewer, larger particles above 1).
    pub coarsen: f32,
    pub steps: u32,
    pub render_every: u32,
    pub width: u32,
    pub height: u32,
    /// Tc or Basic.
    pub method: Method,
    pub switches: TcSwitches,
    /// Where frames, particles and frames.json go (nothing is written without it).
    pub out_dir: Option<PathBuf>,
    pub save_particles: bool,
    /// Time step override (default: the scene's CFL step).
    pub dt: Option<f32>,
    pub camera_distance: f64,
    /// Before the run, time the neighbour search through the grid and through
    /// the octree on the initial particles this many times (0: skip).
    pub neighbour_search_runs: usize,
}

/// One rendered frame, as frames.json lists it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FrameRecord {
    pub frame: u32,
    pub step: u32,
    /// Simulated time (s).
    pub time: f64,
    /// GPU time (ms) of the frame's steps, of its tree (tc: octree; basic: grid) build, and of its cast.
    pub simulate: f64,
    pub tree: f64,
    pub cast: f64,
    pub cast_passes: u32,
    /// Octree builds redone because a buffer outgrew its capacity (their time is in `tree` and `cast`).
    pub tree_rebuilds: u32,
    /// The solver's status after the frame: `particles` (alive), `lost`,
    /// `sunk`, `emitted`, ..., as keys of the frame itself.
    #[serde(flatten)]
    pub solver: StepReport,
    pub image: Option<String>,
    pub particle_file: Option<String>,
}

/// frames.json.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SimulateResult {
    pub scene: String,
    pub method: String,
    pub solver: String,
    pub device: String,
    pub driver: String,
    pub commit: String,
    pub date: String,
    pub timing_source: String,
    pub dt: f32,
    pub steps: u32,
    pub render_every: u32,
    pub width: u32,
    pub height: u32,
    pub initial_particles: usize,
    /// Particle slots the run's buffers hold: the initial particles plus what
    /// the emitters add over `steps`, at most the initial count again (each
    /// frame compacts removed particles away first when a tenth of the slots are empty).
    pub capacity: u32,
    /// GPU memory of the solver, the tree or grid, and the frame.
    pub memory_bytes: u64,
    pub frames: Vec<FrameRecord>,
    /// The grid against the octree for the solver's neighbour search, when asked.
    pub neighbour_search: Option<NeighbourSearch>,
    /// Why the run stopped early, if it did (the frames before are intact).
    pub error: Option<String>,
}

/// The neighbour search measured both ways on one particle set: eq. (1) at
/// every particle's position (a neighbour sum like the solver's density
/// pass), through the uniform grid (the solver's choice) and through the
/// octree's influence cache; GPU medians in ms.
#[derive(Clone, Debug, serde::Serialize)]
pub struct NeighbourSearch {
    pub particles: usize,
    pub runs: usize,
    pub grid_build: f64,
    pub grid_query: f64,
    pub tree_build: f64,
    pub tree_query: f64,
    /// Largest |difference| of the two sums' field values (both exact eq. (1)).
    pub max_value_difference: f64,
}

pub fn measure_neighbour_search(
    ctx: &Context,
    set: &ParticleSet,
    field: &[f32],
    runs: usize,
) -> Result<NeighbourSearch> {
    let basic = BasicRenderer::new(ctx)?;
    let pipelines = octree::OctreePipelines::new(ctx)?;
    let mut built = octree::build_for(ctx, &pipelines, set, field, octree::DEFAULT_MAX_DEPTH)?;
    let (kernel, interpolant) = (crate::Kernel::default(), crate::Interpolant::default());
    let mut timer = GpuTimer::new(ctx, 16)?;
    let (mut gb, mut gq, mut tb, mut tq) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut grid_sums, mut tree_sums) = (Vec::new(), Vec::new());
    // One warm-up round (first dispatches include the driver's compile).
    for run in 0..=runs {
        grid_sums = basic.sample_timed(
            ctx,
            set,
            field,
            &set.positions,
            kernel,
            interpolant,
            Some(&mut timer),
        )?;
        let t = timer.read()?;
        let tree_stats = pipelines.build(ctx, &built.particles, &mut built.tree, &mut timer)?;
        let _ = tree_stats;
        let build: f64 = timer.read()?.iter().map(|(_, ms)| ms).sum();
        tree_sums = pipelines.sample_timed(
            ctx,
            &built.particles,
            &built.tree,
            &set.positions,
            kernel,
            interpolant,
            Some(&mut timer),
        )?;
        let q = timer.read()?;
        if run > 0 {
            gb.push(stage(&t, "build"));
            gq.push(stage(&t, "query"));
            tb.push(build);
            tq.push(stage(&q, "query"));
        }
    }
    let value = |s: &[f32; 2]| {
        crate::data::field::FieldSum::from_gpu(*s)
            .value(interpolant)
            .unwrap_or(0.0)
    };
    let max_value_difference = grid_sums
        .iter()
        .zip(&tree_sums)
        .map(|(a, b)| (value(a) - value(b)).abs())
        .fold(0.0, f64::max);
    let median = |v: &[f64]| crate::app::spread::Spread::of(v).median_ms;
    Ok(NeighbourSearch {
        particles: set.len(),
        runs,
        grid_build: median(&gb),
        grid_query: median(&gq),
        tree_build: median(&tb),
        tree_query: median(&tq),
        max_value_difference,
    })
}

/// Simulates `scene` for `time` seconds (at its CFL step) and returns it
/// with the particles read back once at the end.
pub fn advance(ctx: &Context, mut scene: Scene, time: f64) -> Result<Scene> {
    if !(time >= 0.0 && time.is_finite()) {
        return Err(Error::Invalid(format!(
            "--time {time}: give a time of 0 s or more"
        )));
    }
    if time == 0.0 {
        return Ok(scene);
    }
    let steps = (time / scene.sim.dt as f64).ceil();
    if steps > 1.0e6 {
        return Err(Error::Invalid(format!(
            "--time {time}: {steps} steps of {:.3e} s; give at most 1e6 steps' worth",
            scene.sim.dt
        )));
    }
    let pipes = SphPipelines::new(ctx)?;
    let mut sim = Simulation::new(ctx, &scene.particles, scene.sim.clone(), steps as u32)?;
    sim.run(ctx, &pipes, steps as u32)?;
    scene.particles = sim.read_particles(ctx)?;
    Ok(scene)
}

/// Two particles at the corners of the scene's domain: the box any particle
/// of the run can occupy, for the LOD decision.
fn domain_set(scene: &Scene) -> ParticleSet {
    let (lo, hi) = scene.sim.domain;
    let h = scene
        .particles
        .support
        .iter()
        .fold(0.0f32, |a, b| a.max(*b));
    ParticleSet {
        positions: vec![lo, hi],
        support: vec![h, h],
        ..Default::default()
    }
}

enum Renderer {
    Tc {
        tc: TcRenderer,
        tree: Octree,
        target: TcTarget,
        lod_idle: bool,
    },
    Basic {
        basic: BasicRenderer,
        grid: UniformGrid,
        target: BasicTarget,
    },
}

fn stage(stages: &[(String, f64)], name: &str) -> f64 {
    stages
        .iter()
        .filter(|(n, _)| n == name)
        .map(|(_, t)| t)
        .sum()
}

/// Writes `bytes` to `path` through a temporary file, so that a failure leaves nothing half-written.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

fn save_image(image: &Image, path: &Path) -> Result<()> {
    let mut png = Vec::new();
    image
        .to_rgba8()
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))?;
    write_atomic(path, &png)
}

/// Runs the simulation, rendering every `render_every` steps; `on_frame` sees
/// each frame as it lands. On an unstable step the result so far (with its
/// `error`) is written to frames.json and the error returned.
pub fn run(
    ctx: &Context,
    options: &SimulateOptions,
    mut on_frame: impl FnMut(&FrameRecord),
) -> Result<SimulateResult> {
    if options.steps == 0 || options.render_every == 0 {
        return Err(Error::Invalid(
            "--steps and --render-every must be at least 1".into(),
        ));
    }
    if options.method == Method::Reference {
        return Err(Error::Unsupported(
            "simulate renders on the GPU: --method tc or basic".into(),
        ));
    }
    let mut scene = scenes::by_name_at(&options.scene, options.seed, options.coarsen)?;
    if let Some(dt) = options.dt {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::Invalid(format!(
                "--dt {dt}: give a positive time step"
            )));
        }
        scene.sim.dt = dt;
    }
    let camera = scene.camera.moved_away(options.camera_distance)?;
    let settings = RenderSettings::for_particles(
        &scene.particles,
        camera,
        scene.transfer.clone(),
        options.width,
        options.height,
    )
    .with_edge(Edge::Soft, &scene.particles);
    settings.validate(&scene.particles)?;
    if let Some(dir) = &options.out_dir {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let pipes = SphPipelines::new(ctx)?;
    let mut sim = Simulation::new(ctx, &scene.particles, scene.sim.clone(), options.steps)?;
    let mut renderer = match options.method {
        Method::Tc => {
            let tc = TcRenderer::new(ctx)?;
            let mut tree = Octree::new(
                ctx,
                octree::Capacities::initial(sim.capacity, octree::DEFAULT_MAX_DEPTH),
            )?;
            // Size the tree on the initial state (it grows later if it must).
            let mut timer = GpuTimer::new(ctx, 16)?;
            tc.octree
                .build(ctx, &sim.particles, &mut tree, &mut timer)?;
            // Leaves are at least one smallest support diameter wide, so LOD
            // cannot engage anywhere in the domain if it cannot at that edge.
            let h_min = scene
                .particles
                .support
                .iter()
                .fold(f32::INFINITY, |a, b| a.min(*b));
            let lod_idle = lod_cannot_engage(
                &domain_set(&scene),
                &settings,
                &options.switches,
                SlabShape::default(),
                2.0 * h_min,
            );
            let target = TcTarget::new(
                ctx,
                options.width,
                options.height,
                SlabShape::default().edge,
                settings.mode,
            )?;
            Renderer::Tc {
                tc,
                tree,
                target,
                lod_idle,
            }
        }
        _ => Renderer::Basic {
            basic: BasicRenderer::new(ctx)?,
            grid: UniformGrid::new(ctx, sim.capacity)?,
            target: BasicTarget::new(ctx, options.width, options.height)?,
        },
    };
    let info = ctx.info();
    let mut result = SimulateResult {
        scene: scene.name.clone(),
        method: match options.method {
            Method::Tc => options.switches.label(),
            m => m.name().into(),
        },
        solver: format!(
            "position-based fluids, {} constraint iterations per step",
            crate::sim::sph::ITERATIONS
        ),
        device: info.name.clone(),
        driver: info.driver_info.clone(),
        commit: env!("TOPOCAST_COMMIT").to_string(),
        date: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        timing_source: "GPU timestamps".into(),
        dt: scene.sim.dt,
        steps: options.steps,
        render_every: options.render_every,
        width: options.width,
        height: options.height,
        initial_particles: scene.particles.len(),
        capacity: sim.capacity,
        memory_bytes: 0,
        frames: Vec::new(),
        neighbour_search: None,
        error: None,
    };
    if options.neighbour_search_runs > 0 {
        let field = scene
            .particles
            .select_field(Some("concentration"))?
            .1
            .to_vec();
        result.neighbour_search = Some(measure_neighbour_search(
            ctx,
            &scene.particles,
            &field,
            options.neighbour_search_runs,
        )?);
    }
    let mut timer = GpuTimer::new(ctx, 8)?;
    let mut frame = 0u32;
    while sim.step < options.steps {
        let k = options.render_every.min(options.steps - sim.step);
        let plan = sim.plan_steps(k);
        let mut before = |cmd: ash::vk::CommandBuffer, t: &mut GpuTimer| {
            sim.record_reset_maxima(ctx, cmd);
            sim.record_plan(ctx, &pipes, cmd, &plan);
            t.mark(cmd, "simulate");
        };
        let (image, stages, rebuilds, passes, memory) = match &mut renderer {
            Renderer::Tc {
                tc,
                tree,
                target,
                lod_idle,
            } => {
                let mut stages = tc.render_frame_after(
                    ctx,
                    &sim.particles,
                    tree,
                    target,
                    &settings,
                    &options.switches,
                    *lod_idle,
                    &mut timer,
                    &mut before,
                )?;
                // A tree that outgrew its buffers is rebuilt on the same particles.
                let mut rebuilds = 0;
                while tree.grow_if_overflowed(ctx)? {
                    if rebuilds >= 6 {
                        return Err(Error::Unsupported(
                            "the octree kept outgrowing its buffers; please report this scene"
                                .into(),
                        ));
                    }
                    let again = tc.render_frame(
                        ctx,
                        &sim.particles,
                        tree,
                        target,
                        &settings,
                        &options.switches,
                        *lod_idle,
                        &mut timer,
                    )?;
                    stages.extend(again);
                    rebuilds += 1;
                }
                let passes = stages
                    .iter()
                    .filter(|(n, _)| n == "passes")
                    .map(|(_, p)| *p as u32)
                    .next_back()
                    .unwrap_or(0);
                let memory = tree.bytes() + target.bytes();
                (
                    target.frame.read_image(ctx)?,
                    stages,
                    rebuilds,
                    passes,
                    memory,
                )
            }
            Renderer::Basic {
                basic,
                grid,
                target,
            } => {
                let (stages, passes) = basic.render_frame_after(
                    ctx,
                    &sim.particles,
                    grid,
                    target,
                    &settings,
                    &mut timer,
                    &mut before,
                )?;
                let memory = grid.bytes() + target.bytes();
                (target.frame.read_image(ctx)?, stages, 0, passes, memory)
            }
        };
        result.memory_bytes = result.memory_bytes.max(sim.bytes() + memory);
        let report: StepReport = match sim.report(ctx) {
            Ok(r) => r,
            Err(e) => {
                result.error = Some(e.to_string());
                write_frames_json(options, &result)?;
                return Err(e);
            }
        };
        if image.has_non_finite() {
            return Err(Error::Unsupported(format!(
                "frame {} (step {}) has non-finite pixels; please report this scene",
                frame + 1,
                sim.step
            )));
        }
        frame += 1;
        let mut record = FrameRecord {
            frame,
            step: sim.step,
            time: sim.time(),
            simulate: stage(&stages, "simulate"),
            tree: stage(&stages, "build"),
            cast: stage(&stages, "cast"),
            cast_passes: passes,
            tree_rebuilds: rebuilds,
            solver: report,
            image: None,
            particle_file: None,
        };
        if let Some(dir) = &options.out_dir {
            let name = format!("frame_{frame:04}.png");
            save_image(&image, &dir.join(&name))?;
            record.image = Some(name);
            if options.save_particles {
                let name = format!("frame_{frame:04}.tpcs");
                let set = sim.read_particles(ctx)?;
                write_atomic(&dir.join(&name), &set.to_binary())?;
                record.particle_file = Some(name);
            }
        }
        on_frame(&record);
        result.frames.push(record);
        write_frames_json(options, &result)?;
    }
    Ok(result)
}

fn write_frames_json(options: &SimulateOptions, result: &SimulateResult) -> Result<()> {
    let Some(dir) = &options.out_dir else {
        return Ok(());
    };
    let text = serde_json::to_string_pretty(result).map_err(|e| Error::Invalid(e.to_string()))?;
    write_atomic(&dir.join("frames.json"), (text + "\n").as_bytes())
}
