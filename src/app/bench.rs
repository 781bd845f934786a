//! `topocast bench`: Table 1's grid (every method on every scene) in one
//! process on one device, warm-up then the median and spread of N timed runs
//! (GPU timestamps; CPU wall clock for the reference), each row with its error
//! against the reference image of the same camera and transfer function.
//! Then, in the same run: a sweep of LOD bias and step size for the
//! speed-versus-accuracy chart, scaling with particle count and image size,
//! and the slab-size sweep of section 7.3 with modelled occupancy.

use crate::app::charts::{self, ScalingSeries, TradeoffPoint};
pub use crate::app::spread::Spread;
use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::{Context, GpuTimer};
use crate::octree::{BuiltOctree, OctreeStats, DEFAULT_MAX_DEPTH};
use crate::render::basic::{BasicRenderer, BasicTarget};
use crate::render::grid::UniformGrid;
use crate::render::metrics::{self, ImageError};
use crate::render::occupancy::{DeviceModel, KernelUse, ModelResult};
use crate::render::stats::stage_ms;
use crate::render::tc::{lod_cannot_engage, SlabShape, TcRenderer, TcSwitches, TcTarget};
use crate::render::{reference, Image, RenderMode, RenderSettings};
use crate::{sim::scenes, Camera, ParticleSet, TransferFunction};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::rc::Rc;

pub struct BenchOptions {
    pub scenes: Vec<String>,
    pub width: u32,
    pub height: u32,
    pub runs: usize,
    pub warmup: usize,
    pub out_dir: PathBuf,
    /// Camera distances, as factors of each scene's own view distance (1 = the scene's camera);
    /// the whole grid runs once per distance.
    pub camera_distances: Vec<f64>,
    /// LOD bias and step sweep of tc on every scene (the speed-versus-accuracy chart).
    pub tradeoff: bool,
    /// Time and memory against particle count and image size (the scaling chart).
    pub scaling: bool,
    /// The slab sweep on the first scene (edges x slices below).
    pub slab_sweep: bool,
    /// Particle counts of the random sets (rendered at `scaling_size`) and image sizes (first scene) of the scaling runs.
    pub scaling_particles: Vec<usize>,
    pub scaling_size: (u32, u32),
    pub scaling_sizes: Vec<(u32, u32)>,
    /// Slab edges and slice counts of the slab sweep.
    pub slab_edges: Vec<u32>,
    pub slab_slices: Vec<u32>,
    /// Simulate each scene to this time (s) first: a frame of the running simulation (0: the scene as built).
    pub time: f64,
    /// Particle files benchmarked after the scenes (any format `render` reads),
    /// with a support radius for files without one and the field to render.
    pub inputs: Vec<PathBuf>,
    pub support_radius: Option<f32>,
    pub field: Option<String>,
    /// Only these methods of Table 1's grid (labels as in the table: `basic`,
    /// `tc`, `tc --no-lod`, ...; the reference always runs); empty: all.
    pub methods: Vec<String>,
    /// The error tolerance of every tc row of the grid (`render --tolerance`).
    pub tolerance: f32,
    /// The tolerances of the trade-off sweep's curve.
    pub tolerances: Vec<f32>,
    /// Changes to every scene's view (`--azimuth`, `--eye`, ...), applied
    /// after each camera distance's move.
    pub camera: crate::data::camera::CameraChange,
    /// `--periodic`: every subject wrapped in a periodic box, the one given
    /// or (`Some(None)`) a Phantom file's own.
    pub periodic: Option<Option<[f64; 6]>>,
}

impl BenchOptions {
    /// tc's switches for a row of Table 1's grid: the column's, at the run's tolerance.
    fn grid_switches(&self, column: TcSwitches) -> TcSwitches {
        TcSwitches {
            tolerance: self.tolerance,
            ..column
        }
    }

    fn runs_method(&self, label: &str) -> bool {
        self.methods.is_empty() || self.methods.iter().any(|m| m == label)
    }

    /// The defaults: Table 1's scenes at 800x600, 10^4..10^6 particles,
    /// 256x256..1920x1080, slab edges 4, 8, 16 with 1 to 8 slices.
    pub fn new(out_dir: PathBuf) -> Self {
        BenchOptions {
            scenes: scenes::SCENES.iter().map(|s| s.to_string()).collect(),
            width: 800,
            height: 600,
            runs: 5,
            warmup: 2,
            out_dir,
            camera_distances: vec![1.0],
            tradeoff: true,
            scaling: true,
            slab_sweep: true,
            scaling_particles: SCALING_PARTICLES.to_vec(),
            scaling_size: (320, 240),
            scaling_sizes: SCALING_SIZES.to_vec(),
            slab_edges: SLAB_EDGES.to_vec(),
            slab_slices: SLAB_SLICES.collect(),
            time: 0.0,
            inputs: Vec::new(),
            support_radius: None,
            field: None,
            methods: Vec::new(),
            tolerance: crate::render::tc::DEFAULT_TOLERANCE,
            tolerances: TOLERANCES.to_vec(),
            camera: Default::default(),
            periodic: None,
        }
    }
}

/// One method's timed runs on one view, with its error.
#[derive(Clone, Debug, Serialize)]
pub struct Measured {
    pub method: String,
    pub runs: usize,
    pub timing_source: String,
    pub build: Spread,
    pub cast: Spread,
    pub total: Spread,
    pub error: ImageError,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
    /// The GPU cast's work counters (first frame; frames are deterministic).
    pub work: Option<crate::render::Work>,
    /// A digest of the image's pixel bits (tc's sweeps): equal digests, the
    /// same image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_digest: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchRow {
    pub scene: String,
    pub method: String,
    /// The camera's distance as a factor of the scene's own view distance.
    pub camera_distance: f64,
    pub particles: usize,
    pub runs: usize,
    pub timing_source: String,
    /// Median of the whole frame (build + cast).
    pub median_ms: f64,
    pub build: Spread,
    pub cast: Spread,
    pub total: Spread,
    pub error: Option<ImageError>,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
    /// The GPU cast's work counters (tc and basic), from the last timed frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub work: Option<crate::render::Work>,
}

impl BenchRow {
    pub fn new(scene: &str, camera_distance: f64, particles: usize, m: Measured) -> Self {
        BenchRow {
            scene: scene.to_string(),
            method: m.method,
            camera_distance,
            particles,
            runs: m.runs,
            timing_source: m.timing_source,
            median_ms: m.total.median_ms,
            build: m.build,
            cast: m.cast,
            total: m.total,
            error: Some(m.error),
            memory_bytes: m.memory_bytes,
            fallbacks: m.fallbacks,
            work: m.work,
        }
    }
}

/// What Table 1 says of a scene besides times: steps per ray, particles, nodes.
#[derive(Clone, Debug, Serialize)]
pub struct SceneView {
    pub scene: String,
    pub camera_distance: f64,
    pub particles: usize,
    pub nodes: u32,
    pub depth: u32,
    pub leaf_edge: f32,
    /// Samples along the diagonal of the particles' bounds (Table 1's #steps: reconstruction steps per ray, at most).
    pub steps_per_ray: u32,
    /// Whether some slab's footprint outgrows a leaf, so that LOD can engage.
    pub lod_can_engage: bool,
    /// Keys the tree's sort stage sorts (the influence references), and
    /// their rate: median of timed rebuilds.
    pub sort_keys: u32,
    pub sort_keys_per_s: f64,
}

/// Keys per second of a sort of `keys` keys that took `ms`.
pub fn keys_per_s(keys: u32, ms: f64) -> f64 {
    if ms > 0.0 {
        keys as f64 / (ms * 1e-3)
    } else {
        0.0
    }
}

/// One tc run of the LOD-bias or step sweep.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SweepPoint {
    pub scene: String,
    /// "LOD bias" or "step".
    pub series: String,
    /// The bias, or the step as a factor of the default step.
    pub setting: f64,
    pub method: String,
    pub cast: Spread,
    pub total: Spread,
    /// Against the reference at the default step.
    pub error: ImageError,
    /// The image's digest ([`image_digest`]).
    #[serde(default)]
    pub image_digest: Option<String>,
}

/// One point of the scaling runs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScalingPoint {
    /// "particles" (random sets at the scaling size) or "pixels" (the first scene).
    pub axis: String,
    pub scene: String,
    pub method: String,
    pub particles: usize,
    pub width: u32,
    pub height: u32,
    pub median_ms: f64,
    pub build: Spread,
    pub cast: Spread,
    pub memory_bytes: u64,
    pub error: ImageError,
    /// What the method reported instead of silently cutting work (basic's per-ray loop budget, say).
    pub fallbacks: Vec<String>,
}

/// One slab shape of the slab sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SlabPoint {
    pub scene: String,
    pub edge: u32,
    pub slices: u32,
    pub threads: u32,
    /// Reflected from the SPIR-V under this shape's specialization constants.
    pub shared_bytes: u32,
    /// The slab cache's part of it: weighted sums of edge^2 * slices samples (2 x 4 bytes each).
    pub slab_cache_bytes: u32,
    pub fits_device: bool,
    /// Modelled occupancy per device model (registers unknown: left out, an upper bound),
    /// or why the shape does not fit that model.
    pub occupancy: Vec<ModelResult>,
    pub cast: Option<Spread>,
    pub error: Option<ImageError>,
    pub note: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchResults {
    pub device: String,
    pub driver: String,
    pub api_version: String,
    pub date: String,
    pub commit: String,
    pub width: u32,
    pub height: u32,
    pub runs: usize,
    pub warmup: usize,
    /// Rays each invocation of tc's cast carried at the bench's image size.
    pub tc_rays_per_invocation: u32,
    /// Simulated time of the scenes (s; 0: as built).
    #[serde(default)]
    pub time: f64,
    pub views: Vec<SceneView>,
    pub rows: Vec<BenchRow>,
    pub tradeoff: Vec<SweepPoint>,
    pub scaling: Vec<ScalingPoint>,
    pub slab_sweep: Vec<SlabPoint>,
}

/// Runs `frame` `warmup + runs` times and returns the spread of the timed runs'
/// build, cast and build + cast (stage names as the frame's timer reports them).
fn timed_runs(
    warmup: usize,
    runs: usize,
    progress: &indicatif::ProgressBar,
    mut frame: impl FnMut() -> Result<Vec<(String, f64)>>,
) -> Result<(Spread, Spread, Spread)> {
    let (mut build, mut cast, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for run in 0..warmup + runs {
        let t = frame()?;
        if run >= warmup {
            let get = |k: &str| stage_ms(&t, k);
            build.push(get("build"));
            cast.push(get("cast"));
            total.push(get("build") + get("cast"));
        }
        progress.inc(1);
    }
    Ok((Spread::of(&build), Spread::of(&cast), Spread::of(&total)))
}

/// An f32 setting as the f64 of its shortest decimal (0.07, not
/// 0.07000000298023224), for the JSON and the chart's labels.
fn decimal(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

/// The commit the binary was built from (build.rs; "-dirty" with uncommitted changes).
fn commit() -> String {
    env!("TOPOCAST_COMMIT").to_string()
}

const LOD_BIASES: [f32; 3] = [1.0, 2.0, 3.0];
const STEP_FACTORS: [f32; 3] = [0.5, 2.0, 4.0];
/// The error tolerances of the trade-off sweep's curve.
pub const TOLERANCES: [f32; 10] = [0.0, 0.005, 0.01, 0.02, 0.05, 0.07, 0.1, 0.2, 0.5, 1.0];
pub const SCALING_PARTICLES: [usize; 5] = [10_000, 30_000, 100_000, 300_000, 1_000_000];
pub const SCALING_SIZES: [(u32, u32); 4] = [(256, 256), (640, 480), (1280, 720), (1920, 1080)];
pub const SLAB_EDGES: [u32; 3] = [4, 8, 16];
pub const SLAB_SLICES: std::ops::RangeInclusive<u32> = 1..=8;

/// The renderers and buffers one bench run shares.
struct Bench<'a> {
    ctx: &'a Context,
    options: &'a BenchOptions,
    basic: BasicRenderer,
    tc: TcRenderer,
    timer: GpuTimer,
    progress: indicatif::ProgressBar,
}

/// A scene with its field and transfer function, ready to render.
struct Subject {
    name: String,
    particles: ParticleSet,
    field: Vec<f32>,
    camera: Camera,
    transfer: TransferFunction,
}

/// What the bench runs: the scenes, then the files.
enum SubjectSpec {
    Scene(String),
    File(PathBuf),
}

fn subject_specs(o: &BenchOptions) -> Vec<SubjectSpec> {
    o.scenes
        .iter()
        .map(|s| SubjectSpec::Scene(s.clone()))
        .chain(o.inputs.iter().map(|p| SubjectSpec::File(p.clone())))
        .collect()
}

impl Subject {
    fn scene(ctx: &Context, name: &str, time: f64) -> Result<Self> {
        let scene =
            crate::app::simulate::advance(ctx, scenes::by_name(name, scenes::DEFAULT_SEED)?, time)?;
        let field = scene.particles.select_field(Some(&scene.field))?.1.to_vec();
        Ok(Subject {
            name: scene.name,
            particles: scene.particles,
            field,
            camera: scene.camera,
            transfer: scene.transfer,
        })
    }

    /// A particle file, viewed and coloured as `render --input` does.
    fn file(path: &Path, o: &BenchOptions) -> Result<Self> {
        let particles = ParticleSet::load_with(
            path,
            &crate::data::formats::LoadOptions {
                support_radius: o.support_radius,
            },
        )?;
        let (name, values) = particles.select_field(o.field.as_deref())?;
        let _ = name;
        let field = values.to_vec();
        let domain = ParticleSet::field_range(&field);
        Ok(Subject {
            name: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "input".into()),
            camera: particles.three_quarter_view(),
            particles,
            field,
            transfer: TransferFunction::preset("coolwarm", domain)?,
        })
    }

    /// A scene name or, after the scenes, a file of `--inputs`.
    fn named(ctx: &Context, o: &BenchOptions, spec: &SubjectSpec) -> Result<Self> {
        let mut s = match spec {
            SubjectSpec::Scene(name) => Self::scene(ctx, name, o.time)?,
            SubjectSpec::File(path) => Self::file(path, o)?,
        };
        if let Some(given) = o.periodic {
            let bounds = match (given, spec) {
                (Some(b), _) => b,
                (None, SubjectSpec::File(path)) => std::fs::read(path)
                    .ok()
                    .and_then(|bytes| crate::data::formats::phantom_box(&bytes))
                    .ok_or_else(|| {
                        Error::Invalid(format!(
                            "--periodic: {} names no box; give --box X0,X1,Y0,Y1,Z0,Z1",
                            path.display()
                        ))
                    })?,
                (None, SubjectSpec::Scene(name)) => {
                    return Err(Error::Invalid(format!(
                        "--periodic: scene {name} has no box; give --box X0,X1,Y0,Y1,Z0,Z1"
                    )))
                }
            };
            // The rendered values travel with the images as a column of their own.
            const FIELD: &str = "\u{0}bench field";
            let mut set = std::mem::take(&mut s.particles);
            set.fields
                .push((FIELD.into(), std::mem::take(&mut s.field)));
            let mut images = set.with_periodic_images(bounds, [true; 3])?;
            let k = images.fields.len() - 1;
            s.field = images.fields.remove(k).1;
            s.particles = images;
        }
        Ok(s)
    }

    /// `n` particles uniform in the unit cube, about 30 neighbours each (as `--random`).
    fn random(n: usize) -> Result<Self> {
        let h = 2.0 * (1.0 / n as f32).cbrt();
        let particles = scenes::random_set(n, h, h, scenes::DEFAULT_SEED);
        let field = particles.select_field(Some("value"))?.1.to_vec();
        let domain = ParticleSet::field_range(&field);
        Ok(Subject {
            name: format!("random-{n}"),
            camera: particles.three_quarter_view(),
            particles,
            field,
            transfer: TransferFunction::preset("coolwarm", domain)?,
        })
    }

    fn settings(&self, camera: Camera, width: u32, height: u32) -> RenderSettings {
        RenderSettings::for_particles(
            &self.particles,
            camera,
            self.transfer.clone(),
            width,
            height,
        )
    }
}

fn leaf_edge(stats: &OctreeStats) -> f32 {
    stats.root_edge / (1u32 << stats.depth) as f32
}

impl Bench<'_> {
    fn reference(
        &self,
        s: &Subject,
        settings: &RenderSettings,
        runs: usize,
    ) -> Result<(Measured, Image)> {
        self.progress.set_message(format!("{}: reference", s.name));
        let (mut build, mut cast, mut total) = (Vec::new(), Vec::new(), Vec::new());
        let mut image = None;
        for _ in 0..runs.max(1) {
            let (img, report) = reference::render(&s.particles, &s.field, settings)?;
            let get = |k: &str| stage_ms(&report.timings_ms, k);
            build.push(get("build"));
            cast.push(get("cast"));
            total.push(get("build") + get("cast"));
            image = Some(img);
        }
        let image = image.ok_or_else(|| Error::Invalid("no reference run".into()))?;
        let m = Measured {
            method: "reference".into(),
            runs: runs.max(1),
            timing_source: format!("CPU wall clock, {} threads", rayon::current_num_threads()),
            build: Spread::of(&build),
            cast: Spread::of(&cast),
            total: Spread::of(&total),
            error: metrics::compare(&image, &image)?,
            memory_bytes: 0,
            fallbacks: Vec::new(),
            work: None,
            image_digest: None,
        };
        Ok((m, image))
    }

    /// basic: buffers allocated once, warm-up frames, then timed frames.
    fn basic(
        &mut self,
        s: &Subject,
        settings: &RenderSettings,
        runs: usize,
        truth: &Image,
    ) -> Result<Measured> {
        self.progress.set_message(format!("{}: basic", s.name));
        let ctx = self.ctx;
        let gpu = GpuParticles::upload(ctx, &s.particles, &s.field)?;
        let grid = UniformGrid::new(ctx, gpu.count)?;
        let target = BasicTarget::new(ctx, settings.width, settings.height)?;
        let (basic, timer) = (&self.basic, &mut self.timer);
        let mut passes = 1;
        let (build, cast, total) = timed_runs(self.options.warmup, runs, &self.progress, || {
            let (stages, p) = basic.render_frame(ctx, &gpu, &grid, &target, settings, timer)?;
            passes = p;
            Ok(stages)
        })?;
        let image = target.frame.read_image(ctx)?;
        let flags = target.frame.read_flags(ctx)?;
        Ok(Measured {
            method: "basic".into(),
            runs,
            timing_source: "GPU timestamps".into(),
            build,
            cast,
            total,
            error: metrics::compare(&image, truth)?,
            memory_bytes: gpu.bytes() + grid.bytes() + target.bytes(),
            fallbacks: crate::render::basic::basic_fallbacks(&flags, settings, passes),
            work: Some(crate::render::Work::from_flags(&flags)),
            image_digest: None,
        })
    }

    /// tc with `switches` on a built tree: the octree is rebuilt inside every timed frame.
    #[allow(clippy::too_many_arguments)]
    fn tc(
        &mut self,
        tc: Option<&TcRenderer>,
        s: &Subject,
        built: &BuiltOctree,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
        runs: usize,
        truth: &Image,
    ) -> Result<Measured> {
        let points = [(*switches, settings.clone())];
        let mut m = self.tc_interleaved(tc, s, built, target, &points, runs, truth)?;
        Ok(m.remove(0))
    }

    /// tc at several settings of one scene and camera, their frames taken
    /// in turn (each round renders every setting once): the host's load
    /// drifts over a run, and rounds give every setting the same share of
    /// it, so their times compare as ratios taken together. Frames are
    /// deterministic, so each setting's image and counters are read after
    /// its first frame.
    #[allow(clippy::too_many_arguments)]
    fn tc_interleaved(
        &mut self,
        tc: Option<&TcRenderer>,
        s: &Subject,
        built: &BuiltOctree,
        target: &TcTarget,
        points: &[(TcSwitches, RenderSettings)],
        runs: usize,
        truth: &Image,
    ) -> Result<Vec<Measured>> {
        let ctx = self.ctx;
        let tc = tc.unwrap_or(&self.tc);
        let mut idle = Vec::with_capacity(points.len());
        // (The tree's LOD buffers, read back once for every setting that asks.)
        let mut lod_check = None;
        for (switches, settings) in points {
            let cannot = lod_cannot_engage(
                &s.particles,
                settings,
                switches,
                tc.shape,
                leaf_edge(&built.stats),
            );
            let refused = !cannot && switches.tolerance_checks_lod() && {
                if lod_check.is_none() {
                    lod_check = Some(crate::render::tc::LodCheck::read(ctx, &built.tree)?);
                }
                lod_check
                    .as_ref()
                    .is_some_and(|c| c.refuses(settings, switches))
            };
            idle.push(cannot || refused);
        }
        let warmup = self.options.warmup;
        let mut times = vec![(Vec::new(), Vec::new(), Vec::new()); points.len()];
        let mut seen = Vec::with_capacity(points.len());
        for run in 0..warmup + runs {
            for (i, (switches, settings)) in points.iter().enumerate() {
                self.progress
                    .set_message(format!("{}: {}", s.name, switches.label()));
                let t = tc.render_frame(
                    ctx,
                    &built.particles,
                    &built.tree,
                    target,
                    settings,
                    switches,
                    idle[i],
                    &mut self.timer,
                )?;
                if run == 0 {
                    let image = target.frame.read_image(ctx)?;
                    let flags = target.frame.read_flags(ctx)?;
                    seen.push((
                        metrics::compare(&image, truth)?,
                        flags,
                        image_digest(&image),
                    ));
                }
                if run >= warmup {
                    let get = |k: &str| stage_ms(&t, k);
                    let (build, cast, total) = &mut times[i];
                    build.push(get("build"));
                    cast.push(get("cast"));
                    total.push(get("build") + get("cast"));
                }
                self.progress.inc(1);
            }
        }
        let memory_bytes = built.particles.bytes() + built.tree.bytes() + target.bytes();
        Ok(points
            .iter()
            .zip(times)
            .zip(seen)
            .map(
                |(((switches, settings), (build, cast, total)), (error, flags, digest))| Measured {
                    method: switches.label(),
                    runs,
                    timing_source: "GPU timestamps".into(),
                    build: Spread::of(&build),
                    cast: Spread::of(&cast),
                    total: Spread::of(&total),
                    error,
                    memory_bytes,
                    fallbacks: crate::render::flag_fallbacks(&flags, settings),
                    work: Some(crate::render::Work::from_flags(&flags)),
                    image_digest: Some(digest),
                },
            )
            .collect())
    }

    fn build(&self, s: &Subject) -> Result<BuiltOctree> {
        crate::octree::build_for(
            self.ctx,
            &self.tc.octree,
            &s.particles,
            &s.field,
            DEFAULT_MAX_DEPTH,
        )
    }

    fn target(&self, tc: &TcRenderer, width: u32, height: u32) -> Result<TcTarget> {
        TcTarget::new(self.ctx, width, height, tc.shape.edge, RenderMode::Dvr)
    }
}

/// Total progress steps of a run (each timed or warm-up frame, each reference).
fn progress_steps(o: &BenchOptions) -> u64 {
    let frames = (o.runs + o.warmup) as u64;
    let views = (subject_specs(o).len() * o.camera_distances.len()) as u64;
    let mut n = views * (1 + 6 * frames);
    if o.tradeoff {
        n += subject_specs(o).len() as u64
            * (LOD_BIASES.len() + STEP_FACTORS.len() + o.tolerances.len()) as u64
            * frames;
    }
    if o.scaling {
        let few = (o.runs.min(2) + 1) as u64;
        n += (o.scaling_particles.len() + o.scaling_sizes.len()) as u64 * 2 * few;
    }
    if o.slab_sweep {
        n += (o.slab_edges.len() * o.slab_slices.len()) as u64 * frames;
    }
    n
}

pub fn run(ctx: &Context, options: &BenchOptions) -> Result<BenchResults> {
    if subject_specs(options).is_empty() || options.camera_distances.is_empty() {
        return Err(Error::Invalid(
            "bench needs at least one scene and one camera distance".into(),
        ));
    }
    std::fs::create_dir_all(&options.out_dir).map_err(|e| Error::io(&options.out_dir, e))?;
    let progress = indicatif::ProgressBar::new(progress_steps(options));
    progress.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut bench = Bench {
        ctx,
        options,
        basic: BasicRenderer::new(ctx)?,
        tc: TcRenderer::new(ctx)?,
        timer: GpuTimer::new(ctx, 8)?,
        progress,
    };
    let (w, h, runs) = (options.width, options.height, options.runs);
    let (mut views, mut rows, mut tradeoff, mut scaling, mut slab_sweep) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut first_truth = None;

    for spec in subject_specs(options) {
        let s = Subject::named(ctx, options, &spec)?;
        let mut built = bench.build(&s)?;
        let sort_ms: Vec<f64> = bench
            .tc
            .octree
            .timed_rebuilds(ctx, &mut built, runs.clamp(1, 3))?
            .iter()
            .map(|r| stage_ms(r, "sort"))
            .collect();
        let sort_keys = built.stats.influence_entries;
        let sort_keys_per_s = keys_per_s(sort_keys, Spread::of(&sort_ms).median_ms);
        let target = bench.target(&bench.tc, w, h)?;
        for &distance in &options.camera_distances {
            let camera = options.camera.apply(s.camera.moved_away(distance)?)?;
            let settings = s.settings(camera, w, h);
            let diagonal = {
                let (lo, hi) = s.particles.support_bounds();
                glam::Vec3::from(hi).distance(glam::Vec3::from(lo))
            };
            views.push(SceneView {
                scene: s.name.clone(),
                camera_distance: distance,
                particles: s.particles.len(),
                nodes: built.stats.nodes,
                depth: built.stats.depth,
                leaf_edge: leaf_edge(&built.stats),
                steps_per_ray: (diagonal / settings.step).ceil() as u32,
                lod_can_engage: !lod_cannot_engage(
                    &s.particles,
                    &settings,
                    &TcSwitches::default(),
                    bench.tc.shape,
                    leaf_edge(&built.stats),
                ),
                sort_keys,
                sort_keys_per_s,
            });
            let (m, truth) = bench.reference(&s, &settings, runs.clamp(1, 3))?;
            bench.progress.inc(1);
            let n = s.particles.len();
            rows.push(BenchRow::new(&s.name, distance, n, m));
            if options.runs_method("basic") {
                let m = bench.basic(&s, &settings, runs, &truth)?;
                rows.push(BenchRow::new(&s.name, distance, n, m));
            }
            // (`--methods` names the columns; the tolerance is the run's.)
            let columns: Vec<_> = TcSwitches::table1()
                .into_iter()
                .filter(|column| options.runs_method(&column.label()))
                .map(|column| (options.grid_switches(column), settings.clone()))
                .collect();
            for m in bench.tc_interleaved(None, &s, &built, &target, &columns, runs, &truth)? {
                rows.push(BenchRow::new(&s.name, distance, n, m));
            }
            if distance != options.camera_distances[0] {
                continue;
            }
            // The trade-off sweep, from the first camera: the error tolerance's
            // curve, the paper's LOD rule with a bias, then a uniform step.
            if options.tradeoff {
                let swept = [
                    options
                        .tolerances
                        .iter()
                        .map(|&tolerance| {
                            let switches = TcSwitches {
                                tolerance,
                                ..Default::default()
                            };
                            ("tolerance", tolerance, switches, settings.step)
                        })
                        .collect::<Vec<_>>(),
                    // (The footprint rule alone: tolerance infinite.)
                    LOD_BIASES
                        .iter()
                        .map(|&bias| {
                            let switches = TcSwitches {
                                lod_bias: bias,
                                tolerance: f32::INFINITY,
                                ..Default::default()
                            };
                            ("LOD bias", bias, switches, settings.step)
                        })
                        .collect(),
                    // (Every step of the coarser lattice, no LOD: a uniform step.)
                    STEP_FACTORS
                        .iter()
                        .map(|&f| ("step", f, TcSwitches::exact(), settings.step * f))
                        .collect(),
                ];
                let swept: Vec<_> = swept.into_iter().flatten().collect();
                let points: Vec<_> = swept
                    .iter()
                    .map(|&(_, _, switches, step)| {
                        let mut swept_settings = settings.clone();
                        swept_settings.step = step;
                        (switches, swept_settings)
                    })
                    .collect();
                let measured =
                    bench.tc_interleaved(None, &s, &built, &target, &points, runs, &truth)?;
                for ((series, setting, _, _), m) in swept.into_iter().zip(measured) {
                    tradeoff.push(SweepPoint {
                        scene: s.name.clone(),
                        series: series.into(),
                        setting: decimal(setting),
                        method: if series == "step" {
                            format!("tc, step x{setting}")
                        } else {
                            m.method
                        },
                        cast: m.cast,
                        total: m.total,
                        error: m.error,
                        image_digest: m.image_digest,
                    });
                }
            }
            if first_truth.is_none() {
                first_truth = Some((truth, settings.clone()));
            }
        }
        // The slab sweep on the first scene, from its first camera.
        if options.slab_sweep && slab_sweep.is_empty() {
            if let Some((truth, settings)) = &first_truth {
                slab_sweep = run_slab_sweep(&mut bench, &s, &built, settings, truth)?;
            }
        }
    }

    if options.scaling {
        scaling = run_scaling(&mut bench)?;
    }
    bench.progress.finish_and_clear();
    let info = ctx.info();
    let results = BenchResults {
        device: info.name.clone(),
        driver: format!("{} {}", info.driver_name, info.driver_info),
        api_version: info.api_version.clone(),
        date: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        commit: commit(),
        width: w,
        height: h,
        runs,
        warmup: options.warmup,
        tc_rays_per_invocation: bench.tc.rays_per_invocation(ctx, w as u64 * h as u64),
        time: options.time,
        views,
        rows,
        tradeoff,
        scaling,
        slab_sweep,
    };
    write_outputs(&results, &options.out_dir)?;
    Ok(results)
}

fn run_slab_sweep(
    bench: &mut Bench,
    s: &Subject,
    built: &BuiltOctree,
    settings: &RenderSettings,
    truth: &Image,
) -> Result<Vec<SlabPoint>> {
    let ctx = bench.ctx;
    let info = ctx.info().clone();
    let models = DeviceModel::all(&info);
    let frames = (bench.options.runs + bench.options.warmup) as u64;
    let mut points = Vec::new();
    for &edge in &bench.options.slab_edges {
        for &slices in &bench.options.slab_slices {
            let shape = SlabShape { edge, slices };
            let threads = edge * edge;
            let slab_cache_bytes = 2 * 4 * threads * slices;
            let spec =
                crate::render::tc::specialization(shape, &TcSwitches::default(), RenderMode::Dvr);
            let shared_bytes = crate::gpu::shaders::find("raycast/tc")
                .ok_or_else(|| Error::Unsupported("raycast/tc is not in the manifest".into()))?
                .reflect_with(&spec)
                .map_err(Error::Unsupported)?
                .shared_bytes;
            let kernel = KernelUse {
                threads,
                registers: None,
                shared_bytes,
            };
            let occupancy = models.iter().map(|m| ModelResult::of(m, &kernel)).collect();
            let mut point = SlabPoint {
                scene: s.name.clone(),
                edge,
                slices,
                threads,
                shared_bytes,
                slab_cache_bytes,
                fits_device: shared_bytes <= info.max_shared_memory_bytes
                    && threads <= info.max_workgroup_invocations,
                occupancy,
                cast: None,
                error: None,
                note: String::new(),
            };
            if !point.fits_device {
                point.note = format!(
                    "does not fit {}: {} bytes of shared memory (limit {}), {} invocations (limit {})",
                    info.name, shared_bytes, info.max_shared_memory_bytes, threads, info.max_workgroup_invocations
                );
                bench.progress.inc(frames);
                points.push(point);
                continue;
            }
            let result = (|| -> Result<Measured> {
                let tc =
                    TcRenderer::with_shape_and_octree(ctx, shape, Rc::clone(&bench.tc.octree))?;
                let target = bench.target(&tc, settings.width, settings.height)?;
                let switches = TcSwitches::default();
                let runs = bench.options.runs;
                bench.tc(
                    Some(&tc),
                    s,
                    built,
                    &target,
                    settings,
                    &switches,
                    runs,
                    truth,
                )
            })();
            match result {
                Ok(m) => {
                    point.cast = Some(m.cast);
                    point.error = Some(m.error);
                }
                Err(e) => point.note = format!("failed: {e}"),
            }
            points.push(point);
        }
    }
    Ok(points)
}

fn run_scaling(bench: &mut Bench) -> Result<Vec<ScalingPoint>> {
    let o = bench.options;
    let runs = o.runs.clamp(1, 2);
    let mut points = Vec::new();
    let mut measure = |bench: &mut Bench, axis: &str, s: &Subject, w: u32, h: u32| -> Result<()> {
        let settings = s.settings(s.camera, w, h);
        let (_, truth) = bench.reference(s, &settings, 1)?;
        let built = bench.build(s)?;
        let target = bench.target(&bench.tc, w, h)?;
        // One warm-up frame is enough here: these runs show trends, not Table 1.
        let point = |m: Measured| ScalingPoint {
            axis: axis.into(),
            scene: s.name.clone(),
            method: m.method,
            particles: s.particles.len(),
            width: w,
            height: h,
            median_ms: m.total.median_ms,
            build: m.build,
            cast: m.cast,
            memory_bytes: m.memory_bytes,
            error: m.error,
            fallbacks: m.fallbacks,
        };
        let m = bench.basic(s, &settings, runs, &truth)?;
        points.push(point(m));
        let m = bench.tc(
            None,
            s,
            &built,
            &target,
            &settings,
            &TcSwitches::default(),
            runs,
            &truth,
        )?;
        points.push(point(m));
        Ok(())
    };
    for &n in &o.scaling_particles {
        let s = Subject::random(n)?;
        measure(bench, "particles", &s, o.scaling_size.0, o.scaling_size.1)?;
    }
    let s = Subject::named(bench.ctx, o, &subject_specs(o)[0])?;
    for &(w, h) in &o.scaling_sizes {
        measure(bench, "pixels", &s, w, h)?;
    }
    Ok(points)
}

fn write_outputs(results: &BenchResults, dir: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(results).map_err(|e| Error::Invalid(e.to_string()))?;
    let path = dir.join("results.json");
    std::fs::write(&path, json + "\n").map_err(|e| Error::io(&path, e))?;
    let path = dir.join("table.md");
    std::fs::write(&path, table_markdown(results)).map_err(|e| Error::io(&path, e))?;
    draw_charts(&PlotInput::of(results), dir)
}

/// What the charts need of a run: enough of results.json to draw them again
/// (`topocast bench --replot DIR`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlotInput {
    pub device: String,
    pub width: u32,
    pub height: u32,
    pub runs: usize,
    pub rows: Vec<BenchRow>,
    #[serde(default)]
    pub tradeoff: Vec<SweepPoint>,
    #[serde(default)]
    pub scaling: Vec<ScalingPoint>,
    #[serde(default)]
    pub slab_sweep: Vec<SlabPlot>,
}

/// The slab sweep's numbers the chart needs (read back from results.json).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SlabPlot {
    pub edge: u32,
    pub slices: u32,
    pub cast: Option<Spread>,
    pub occupancy: Vec<ModelPlot>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelPlot {
    pub model: String,
    pub occupancy: Option<OccupancyPlot>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct OccupancyPlot {
    pub occupancy: f64,
}

impl PlotInput {
    fn of(r: &BenchResults) -> Self {
        PlotInput {
            device: r.device.clone(),
            width: r.width,
            height: r.height,
            runs: r.runs,
            rows: r.rows.clone(),
            tradeoff: r.tradeoff.clone(),
            scaling: r.scaling.clone(),
            slab_sweep: r
                .slab_sweep
                .iter()
                .map(|p| SlabPlot {
                    edge: p.edge,
                    slices: p.slices,
                    cast: p.cast.clone(),
                    occupancy: p
                        .occupancy
                        .iter()
                        .map(|m| ModelPlot {
                            model: m.model.to_string(),
                            occupancy: m.occupancy.as_ref().map(|o| OccupancyPlot {
                                occupancy: o.occupancy,
                            }),
                        })
                        .collect(),
                })
                .collect(),
        }
    }
}

/// Draws speed-vs-accuracy.png and scaling.png again from DIR/results.json.
pub fn replot(dir: &Path) -> Result<()> {
    let path = dir.join("results.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let input: PlotInput = serde_json::from_str(&text)
        .map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))?;
    draw_charts(&input, dir)
}

fn draw_charts(results: &PlotInput, dir: &Path) -> Result<()> {
    let title = format!(
        "{}, {}x{}, median of {} runs",
        results.device, results.width, results.height, results.runs
    );
    charts::speed_vs_accuracy(
        &dir.join("speed-vs-accuracy.png"),
        &format!("Cast time against error ({title})"),
        &tradeoff_points(results),
    )?;
    let series = |axis: &str| -> Vec<ScalingSeries> {
        let mut methods: Vec<&str> = results
            .scaling
            .iter()
            .filter(|p| p.axis == axis)
            .map(|p| p.method.as_str())
            .collect();
        methods.sort();
        methods.dedup();
        methods
            .iter()
            .map(|m| ScalingSeries {
                label: m.to_string(),
                points: results
                    .scaling
                    .iter()
                    .filter(|p| p.axis == axis && p.method == *m)
                    .map(|p| {
                        let x = if axis == "particles" {
                            p.particles as f64
                        } else {
                            (p.width * p.height) as f64
                        };
                        (x, p.median_ms, p.memory_bytes as f64)
                    })
                    .collect(),
            })
            .collect()
    };
    charts::scaling(
        &dir.join("scaling.png"),
        &format!("Scaling: {}", results.device),
        &series("particles"),
        &series("pixels"),
    )?;
    if results.slab_sweep.is_empty() {
        return Ok(());
    }
    let shapes: Vec<charts::SlabShapePoint> = results
        .slab_sweep
        .iter()
        .map(|p| charts::SlabShapePoint {
            edge: p.edge,
            slices: p.slices,
            cast_ms: p.cast.as_ref().map(|c| c.median_ms),
            occupancy: p
                .occupancy
                .iter()
                .filter(|m| m.model != "device")
                .filter_map(|m| Some((m.model.clone(), m.occupancy.as_ref()?.occupancy)))
                .collect(),
        })
        .collect();
    charts::slab_sweep(
        &dir.join("slab-sweep.png"),
        &format!(
            "Slab sweep: {}, {}x{}",
            results.device, results.width, results.height
        ),
        &shapes,
    )
}

/// Every method (from the first camera) and every sweep point, for the chart.
pub fn tradeoff_points(r: &PlotInput) -> Vec<TradeoffPoint> {
    let first = r.rows.first().map(|row| row.camera_distance).unwrap_or(1.0);
    let mut points: Vec<TradeoffPoint> = r
        .rows
        .iter()
        .filter(|row| row.camera_distance == first && row.method != "reference")
        .filter_map(|row| {
            Some(TradeoffPoint {
                scene: row.scene.clone(),
                series: "methods".into(),
                label: short_label(&row.method),
                cast_ms: row.cast.median_ms,
                rmse: row.error.as_ref()?.rmse,
            })
        })
        .collect();
    points.extend(r.tradeoff.iter().map(|p| TradeoffPoint {
        scene: p.scene.clone(),
        series: p.series.clone(),
        label: match p.series.as_str() {
            "step" => format!("step x{}", p.setting),
            "tolerance" => format!("E {}", p.setting),
            _ => format!("bias {}", p.setting),
        },
        cast_ms: p.cast.median_ms,
        rmse: p.error.rmse,
    }));
    points
}

/// A digest of an image's pixel bits: two images with equal digests are
/// (barring a 64-bit collision) the same image, bit for bit. Compare
/// digests of one run only: std's hasher may change between Rust releases.
pub fn image_digest(image: &Image) -> String {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (image.width, image.height).hash(&mut h);
    for p in &image.pixels {
        for c in p {
            c.to_bits().hash(&mut h);
        }
    }
    format!("{:016x}", h.finish())
}

/// Per scene of the sweep, how the tolerance curve fares against its
/// LOD-bias and step points ([`Dominance`]).
/// A tolerance dominates a point when its median cast is at most the
/// point's and its RMSE at most the point's. It matches one when it renders
/// the very same image (equal digests) at a cast within the point's spread
/// (its fastest run at most the point's slowest): the same pixels, and
/// times that the host's noise does not separate.
pub fn tolerance_dominance(points: &[SweepPoint]) -> Vec<Dominance> {
    let mut scenes: Vec<&str> = points.iter().map(|p| p.scene.as_str()).collect();
    scenes.dedup();
    scenes
        .into_iter()
        .map(|scene| {
            let mine = || points.iter().filter(move |p| p.scene == scene);
            let curve: Vec<&SweepPoint> = mine().filter(|p| p.series == "tolerance").collect();
            let others: Vec<&SweepPoint> = mine().filter(|p| p.series != "tolerance").collect();
            let dominated = |o: &SweepPoint| {
                curve
                    .iter()
                    .any(|c| c.cast.median_ms <= o.cast.median_ms && c.error.rmse <= o.error.rmse)
            };
            let matched = |o: &SweepPoint| {
                curve.iter().any(|c| {
                    c.image_digest.is_some()
                        && c.image_digest == o.image_digest
                        && c.cast.min_ms <= o.cast.max_ms
                })
            };
            let mut d = Dominance {
                scene: scene.to_string(),
                points: others.len(),
                dominated: 0,
                matched: Vec::new(),
                neither: Vec::new(),
            };
            for o in others {
                if dominated(o) {
                    d.dominated += 1;
                } else if matched(o) {
                    d.matched.push(o.method.clone());
                } else {
                    d.neither.push(o.method.clone());
                }
            }
            d
        })
        .collect()
}

/// One scene's [`tolerance_dominance`].
#[derive(Clone, Debug, PartialEq)]
pub struct Dominance {
    pub scene: String,
    /// LOD-bias and step points.
    pub points: usize,
    /// Points some tolerance is at least as fast and as accurate as.
    pub dominated: usize,
    /// Points not dominated that some tolerance matches (the same image).
    pub matched: Vec<String>,
    /// Points neither dominated nor matched.
    pub neither: Vec<String>,
}

fn short_label(method: &str) -> String {
    match method {
        "tc --no-node-cache" => "no_nc".into(),
        "tc --no-influence-cache" => "no_ic".into(),
        "tc --no-slab-cache" => "no_sc".into(),
        "tc --no-lod" => "no_lod".into(),
        m => m.into(),
    }
}

/// The paper's Table 1 (GTX 280, GTX 480 in parentheses): #steps, #ptcls, #nodes, tree, tc_cast, no_nc, no_ic, no_sc, no_lod, basic.
const PAPER: [(&str, [&str; 10]); 3] = [
    (
        "tsensor",
        [
            "2048",
            "50k",
            "10k",
            "11 (7)",
            "25 (4)",
            "132 (27)",
            "204 (57)",
            "103 (16)",
            "50 (11)",
            "634 (201)",
        ],
    ),
    (
        "fountain",
        [
            "512",
            "60k",
            "6k",
            "15 (5)",
            "21 (4)",
            "251 (31)",
            "550 (51)",
            "230 (9)",
            "90 (9)",
            "971 (205)",
        ],
    ),
    (
        "dam",
        [
            "512",
            "130k",
            "25k",
            "20 (12)",
            "45 (7)",
            "274 (89)",
            "510 (109)",
            "256 (38)",
            "88 (19)",
            "1115 (530)",
        ],
    ),
];

const TABLE1_METHODS: [&str; 6] = [
    "tc",
    "tc --no-node-cache",
    "tc --no-influence-cache",
    "tc --no-slab-cache",
    "tc --no-lod",
    "basic",
];

fn thousands(n: f64) -> String {
    if n >= 1e9 {
        format!("{:.2}G", n / 1e9)
    } else if n >= 1e6 {
        format!("{:.1}M", n / 1e6)
    } else if n >= 1000.0 {
        format!("{:.0}k", n / 1000.0)
    } else {
        format!("{n:.0}")
    }
}

pub fn table_markdown(r: &BenchResults) -> String {
    let mut s = format!(
        "Device: {} ({}), Vulkan {}; {}x{}, median of {} runs after {} warm-up; tc casts {} rays per invocation; commit {}; {}.\n\n",
        r.device,
        r.driver,
        r.api_version,
        r.width,
        r.height,
        r.runs,
        r.warmup,
        r.tc_rays_per_invocation,
        r.commit,
        r.date
    );
    let mut distances: Vec<f64> = r.views.iter().map(|v| v.camera_distance).collect();
    distances.dedup();
    distances.sort_by(f64::total_cmp);
    distances.dedup();
    for d in &distances {
        s.push_str(&format!(
            "### Table 1 layout, camera at {d}x the scene's distance: times in ms (this run), the paper's GTX 280 (GTX 480) below each scene\n\n"
        ));
        s.push_str("| Simulation | #steps | #ptcls | #nodes | tree | tc_cast | no_nc | no_ic | no_sc | no_lod | basic | LOD can engage | sort keys | sort keys/s |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for v in r.views.iter().filter(|v| v.camera_distance == *d) {
            let row = |m: &str| {
                r.rows
                    .iter()
                    .find(|x| x.scene == v.scene && x.camera_distance == *d && x.method == m)
            };
            let tree = row("tc")
                .map(|x| format!("{:.0}", x.build.median_ms))
                .unwrap_or_default();
            let cells: Vec<String> = TABLE1_METHODS
                .iter()
                .map(|m| {
                    row(m)
                        .map(|x| format!("{:.0}", x.cast.median_ms))
                        .unwrap_or_default()
                })
                .collect();
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.2e} |\n",
                v.scene,
                v.steps_per_ray,
                thousands(v.particles as f64),
                thousands(v.nodes as f64),
                tree,
                cells.join(" | "),
                if v.lod_can_engage { "yes" } else { "no" },
                thousands(v.sort_keys as f64),
                v.sort_keys_per_s
            ));
            if let Some((_, p)) = PAPER.iter().find(|(n, _)| *n == v.scene) {
                s.push_str(&format!("| {} (paper) | {} | |\n", v.scene, p.join(" | ")));
            }
        }
        s.push_str("\nError of each cell against the f64 reference: RMSE / share of covered pixels off by > 3 %\n\n");
        s.push_str("| Simulation | tc_cast | no_nc | no_ic | no_sc | no_lod | basic |\n");
        s.push_str("|---|---|---|---|---|---|---|\n");
        for v in r.views.iter().filter(|v| v.camera_distance == *d) {
            let cells: Vec<String> = TABLE1_METHODS
                .iter()
                .map(|m| {
                    r.rows
                        .iter()
                        .find(|x| x.scene == v.scene && x.camera_distance == *d && x.method == *m)
                        .and_then(|x| x.error.as_ref())
                        .map(|e| {
                            format!(
                                "{:.1e} / {:.2} %",
                                e.rmse,
                                100.0 * e.frac_covered_pixels_over_3pct
                            )
                        })
                        .unwrap_or_default()
                })
                .collect();
            s.push_str(&format!("| {} | {} |\n", v.scene, cells.join(" | ")));
        }
        s.push('\n');
    }

    s.push_str("### Every row\n\n");
    s.push_str("| scene | camera | particles | method | build ms | cast ms | total ms (min-max) | RMSE | max abs | PSNR dB | px > 3 % | covered px > 3 % |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let e = row.error.as_ref();
        s.push_str(&format!(
            "| {} | {}x | {} | {} | {:.1} | {:.1} | {:.1} ({:.1}-{:.1}) | {} |\n",
            row.scene,
            row.camera_distance,
            row.particles,
            row.method,
            row.build.median_ms,
            row.cast.median_ms,
            row.total.median_ms,
            row.total.min_ms,
            row.total.max_ms,
            e.map(error_cells).unwrap_or_else(|| " | | | | ".into()),
        ));
    }

    if r.rows.iter().any(|row| row.work.is_some()) {
        s.push_str("\n### Work done per frame (GPU counters): candidate tests per useful pair, and per sample\n\n");
        s.push_str("| scene | camera | method | samples | candidate tests | useful pairs | tests / useful pair | kernel evaluations | references read | barriers | node-cache fills |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
        for row in &r.rows {
            let Some(w) = &row.work else { continue };
            s.push_str(&format!(
                "| {} | {}x | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                row.scene,
                row.camera_distance,
                row.method,
                thousands(w.samples as f64),
                thousands(w.candidate_tests as f64),
                thousands(w.useful_pairs as f64),
                w.tests_per_useful_pair()
                    .map(|x| format!("{x:.2}"))
                    .unwrap_or_default(),
                thousands(w.kernel_evaluations as f64),
                thousands(w.references_read as f64),
                thousands(w.barriers as f64),
                thousands(w.node_cache_fills as f64),
            ));
        }
    }

    if !r.tradeoff.is_empty() {
        s.push_str("\n### Tolerance, LOD bias and step sweep (tc, first camera; error against the reference at the default step)\n\n");
        s.push_str("The tolerance rows are tc at `--tolerance E`; the LOD-bias rows the footprint rule alone (`--tolerance inf`) with `--lod-bias`; the step rows exact tc (`--tolerance 0`) at a uniform step.\n\n");
        s.push_str("| scene | setting | cast ms (min-max) | RMSE | max abs | PSNR dB | px > 3 % | covered px > 3 % |\n");
        s.push_str("|---|---|---|---|---|---|---|---|\n");
        for p in &r.tradeoff {
            s.push_str(&format!(
                "| {} | {} | {:.1} ({:.1}-{:.1}) | {} |\n",
                p.scene,
                p.method,
                p.cast.median_ms,
                p.cast.min_ms,
                p.cast.max_ms,
                error_cells(&p.error)
            ));
        }
        s.push('\n');
        for d in tolerance_dominance(&r.tradeoff) {
            s.push_str(&format!(
                "- {}: some tolerance is at least as fast (median cast) and as accurate (RMSE) as {} of the {} LOD-bias and step points{}{}\n",
                d.scene,
                d.dominated,
                d.points,
                if d.matched.is_empty() {
                    String::new()
                } else {
                    format!(
                        "; renders the same image within the runs' spread as {}",
                        d.matched.join(", ")
                    )
                },
                if d.neither.is_empty() {
                    String::new()
                } else {
                    format!("; neither: {}", d.neither.join(", "))
                }
            ));
        }
    }

    if !r.slab_sweep.is_empty() {
        s.push_str("\n### Slab sweep (tc, first scene and camera; occupancy modelled with registers left out, an upper bound)\n\n");
        let models: Vec<&str> = r.slab_sweep[0].occupancy.iter().map(|o| o.model).collect();
        s.push_str(&format!(
            "| slab | threads | shared bytes | slab cache bytes | {} | cast ms | RMSE | covered px > 3 % | note |\n",
            models.iter().map(|m| format!("occupancy {m}")).collect::<Vec<_>>().join(" | ")
        ));
        s.push_str(&format!(
            "|---|---|---|---|{}---|---|---|---|\n",
            "---|".repeat(models.len())
        ));
        for p in &r.slab_sweep {
            let occ: Vec<String> = p
                .occupancy
                .iter()
                .map(|m| match &m.occupancy {
                    Some(o) => format!("{:.3} ({})", o.occupancy, o.limited_by.name()),
                    None => "does not fit".into(),
                })
                .collect();
            s.push_str(&format!(
                "| {}x{}x{} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                p.edge,
                p.edge,
                p.slices,
                p.threads,
                p.shared_bytes,
                p.slab_cache_bytes,
                occ.join(" | "),
                p.cast
                    .as_ref()
                    .map(|c| format!("{:.1}", c.median_ms))
                    .unwrap_or_else(|| "—".into()),
                p.error
                    .as_ref()
                    .map(|e| format!("{:.1e}", e.rmse))
                    .unwrap_or_else(|| "—".into()),
                p.error
                    .as_ref()
                    .map(|e| format!("{:.2} %", 100.0 * e.frac_covered_pixels_over_3pct))
                    .unwrap_or_else(|| "—".into()),
                p.note
            ));
        }
    }

    if !r.scaling.is_empty() {
        s.push_str("\n### Scaling (one warm-up, median of at most 2 runs)\n\n");
        s.push_str("| axis | scene | particles | size | method | build ms | cast ms | total ms | memory MiB | RMSE | covered px > 3 % | fallbacks |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for p in &r.scaling {
            s.push_str(&format!(
                "| {} | {} | {} | {}x{} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1e} | {:.2} % | {} |\n",
                p.axis,
                p.scene,
                p.particles,
                p.width,
                p.height,
                p.method,
                p.build.median_ms,
                p.cast.median_ms,
                p.median_ms,
                p.memory_bytes as f64 / (1 << 20) as f64,
                p.error.rmse,
                100.0 * p.error.frac_covered_pixels_over_3pct,
                p.fallbacks.join("; ")
            ));
        }
    }
    s
}

fn error_cells(e: &ImageError) -> String {
    format!(
        "{:.2e} | {:.2e} | {} | {:.3} % | {:.2} %",
        e.rmse,
        e.max_abs,
        if e.psnr_db >= 200.0 {
            "exact".to_string()
        } else {
            format!("{:.1}", e.psnr_db)
        },
        100.0 * e.frac_pixels_over_3pct,
        100.0 * e.frac_covered_pixels_over_3pct
    )
}
