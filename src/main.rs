//! The `topocast` command line.

// `!(x > 0.0)` rejects NaN too, on purpose (see lib.rs).
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use topocast::render::stats::{RenderStats, Timings};
use topocast::render::{
    basic::BasicRenderer, reference, Edge, Image, Method, RenderMode, RenderReport, RenderSettings,
};
use topocast::{
    render::metrics, sim::scenes, Camera, Context, Error, Interpolant, Kernel, ParticleSet, Result,
    TransferFunction,
};

#[derive(Parser)]
#[command(
    name = "topocast",
    version,
    about = "Topology-cached volume raycasting of SPH particles on the GPU (Vulkan)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene or a particle file to a PNG.
    Render(RenderArgs),
    /// Evaluate the field of eq. (1) at points (one line per point).
    Sample(SampleArgs),
    /// The field of eq. (1) on a cross-section plane (NaN where no support covers a pixel).
    Slice(SliceArgs),
    /// Column projection along an axis: the kernel integrated along each pixel's line of sight (SPLASH's default view).
    Project(ProjectArgs),
    /// The field of eq. (1) at the cell centres of a box (.npy or ParaView's .vti).
    Grid(GridArgs),
    /// Build the octree on the GPU and report its shape, memory and stage timings.
    Tree(TreeArgs),
    /// Time every method on every scene against the reference (writes results.json and table.md).
    Bench(BenchArgs),
    /// Shared memory, workgroup and subgroup size of every pipeline, and modelled occupancy (section 7.3).
    Occupancy(OccupancyArgs),
    /// Run a built-in scene with the GPU SPH solver, rendering every K steps (writes numbered PNGs and frames.json).
    Simulate(SimulateArgs),
    /// An interactive window: orbit, pan, zoom; play, pause and step a simulation (X11; xvfb-run works).
    View(ViewArgs),
    /// Drive every method into the regimes where its assumptions break; error, time and behaviour per cell (STABILITY.md).
    Stability(StabilityArgs),
    /// Describe the Vulkan adapter topocast would use.
    Info {
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Args, Clone)]
struct SourceArgs {
    /// A built-in scene: dam, fountain or tsensor.
    #[arg(long, conflicts_with = "input", required_unless_present_any = ["input", "random"])]
    scene: Option<String>,
    /// A particle file: CSV (x,y,z,h + fields) or topocast binary.
    #[arg(long)]
    input: Option<PathBuf>,
    /// N particles uniform in the unit cube (about 30 neighbours each), for scaling runs.
    #[arg(long, conflicts_with_all = ["scene", "input"])]
    random: Option<usize>,
    /// Seed of the built-in scene.
    #[arg(long, default_value_t = scenes::DEFAULT_SEED)]
    seed: u64,
    /// Scalar field to render (default: the scene's, or the file's first).
    #[arg(long)]
    field: Option<String>,
    #[arg(long, value_enum, default_value_t = Kernel::WendlandC2)]
    kernel: Kernel,
    #[arg(long, value_enum, default_value_t = Interpolant::Shepard)]
    interpolant: Interpolant,
    /// Free-surface model: soft (opacity fades with the kernel-weight sum) or hard (plain eq. (1)).
    #[arg(long, value_enum, default_value_t = Edge::Soft)]
    edge: Edge,
    /// Place the camera this many times as far from its target as the scene's own view (same direction and field of view).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    camera_distance: f64,
    /// Support radius h of every particle (files that carry none, as SPlisHSPlasH's VTK and bgeo, need it).
    #[arg(long)]
    support_radius: Option<f32>,
    /// What the particles' h is: the support radius (topocast's meaning), or the smoothing length of the code that wrote them, multiplied by the kernel's support factor (M4 cubic 2, M5 quartic 2.5, M6 quintic 3, Wendland C2/C4/C6 2, as Phantom and SPLASH).
    #[arg(long, value_enum, default_value_t = HMeans::Support)]
    h_means: HMeans,
    /// Support radius over smoothing length for codes whose convention differs from the kernel's default (SWIFT, SPlisHSPlasH); implies --h-means smoothing-length.
    #[arg(long)]
    support_factor: Option<f64>,
    /// Built-in scenes: simulate to this time (s) with the GPU solver first (0: the scene as built).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    time: f64,
    /// Periodic boundaries: each particle's support wraps across the box's faces (minimum image). The box is --box, or the Phantom header's xmin..zmax.
    #[arg(long)]
    periodic: bool,
    /// The periodic box X0,X1,Y0,Y1,Z0,Z1 (with --periodic).
    #[arg(long = "box", value_parser = parse_bounds, allow_hyphen_values = true, requires = "periodic")]
    periodic_box: Option<[f64; 6]>,
}

/// The meaning of a particle's h (`--h-means`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum HMeans {
    /// h is the support radius: W(r, h) = 0 for r >= h.
    Support,
    /// h is a smoothing length: the support is the kernel's factor times h.
    SmoothingLength,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    source: SourceArgs,
    #[arg(long, value_enum, default_value_t = Method::Tc)]
    method: Method,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "800x600", value_parser = parse_size)]
    size: (u32, u32),
    /// Output PNG (default: <scene>-<method>.png).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the stats JSON here.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Also write the image as linear premultiplied RGBA, float32, shape
    /// (height, width, 4), row 0 at the top (NumPy .npy).
    #[arg(long)]
    linear: Option<PathBuf>,
    /// Also render with this method and report the error against it.
    #[arg(long, value_enum)]
    compare_to: Option<Method>,
    /// Sample spacing along the ray (default: a quarter of the mean support radius).
    #[arg(long)]
    step: Option<f32>,
    /// Transfer function: a preset name or a file (see docs/model.md).
    #[arg(long)]
    tf: Option<String>,
    /// Write the reference image of --compare-to here too.
    #[arg(long)]
    compare_out: Option<PathBuf>,
    /// What rays show: the volume (dvr), a shaded isosurface (iso), or both (mixed); iso and mixed need tc or reference.
    #[arg(long, value_enum, default_value_t = RenderMode::Dvr)]
    mode: RenderMode,
    /// The isosurface's field value (default: the middle of the transfer domain).
    #[arg(long)]
    iso: Option<f32>,
    /// The isosurface's opacity in mixed mode.
    #[arg(long, default_value_t = topocast::render::DEFAULT_ISO_OPACITY)]
    iso_opacity: f32,
    /// Sub-pixel rule: grow every support radius to at least this many pixel
    /// footprints at its depth, so far particles cannot fall between rays
    /// (1 is SPLASH's rule; 0, the default, renders the particles as given).
    #[arg(long, default_value_t = 0.0)]
    min_support_pixels: f64,
    /// tc: rays each invocation carries (a power of two; default: as many as
    /// make a subgroup carry 16 rays, 2 on lavapipe, 1 on GPUs). The image is
    /// the same; for profiling the GPU's layout on a CPU driver.
    #[arg(long, value_name = "N")]
    rays_per_invocation: Option<u32>,
    #[command(flatten)]
    tc: TcArgs,
    #[command(flatten)]
    camera: CameraArgs,
    #[command(flatten)]
    look: LookArgs,
    /// Render N frames around the target (a full turn of azimuth from the view's own), numbered as --out says (default turntable_%04d.png).
    #[arg(long, value_name = "N")]
    turntable: Option<u32>,
}

/// Where the camera stands (`render`, `view`): each flag replaces one part
/// of the scene's own view; the orbit angles keep its target and distance.
#[derive(Args, Clone, Default)]
struct CameraArgs {
    /// Degrees around the up axis (0: from the side of +z, or of +x where up is z; 90: a quarter turn, right-handed about up).
    #[arg(long, allow_hyphen_values = true)]
    azimuth: Option<f64>,
    /// Degrees above the plane normal to up (within -90..90).
    #[arg(long, allow_hyphen_values = true)]
    elevation: Option<f64>,
    /// The eye X,Y,Z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    eye: Option<[f64; 3]>,
    /// The point looked at X,Y,Z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    target: Option<[f64; 3]>,
    /// The up vector X,Y,Z.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    up: Option<[f64; 3]>,
    /// Vertical field of view in degrees.
    #[arg(long)]
    fov: Option<f64>,
    /// Orthographic: parallel rays, framing the plane through the target as the perspective view does (its image is 2 distance tan(fov / 2) high).
    #[arg(long)]
    ortho: bool,
}

impl CameraArgs {
    fn change(&self) -> topocast::data::camera::CameraChange {
        topocast::data::camera::CameraChange {
            eye: self.eye,
            target: self.target,
            up: self.up,
            fov_y_deg: self.fov,
            azimuth_deg: self.azimuth,
            elevation_deg: self.elevation,
            ortho: self.ortho.then_some(true),
        }
    }

    fn apply(&self, camera: Camera) -> Result<Camera> {
        self.change().apply(camera)
    }
}

/// How an image of values looks: its colours' domain, a colour bar, the background.
#[derive(Args, Clone, Default)]
struct LookArgs {
    /// The transfer function's domain MIN,MAX (default: the field's range).
    #[arg(long, value_parser = parse_domain, allow_hyphen_values = true)]
    domain: Option<[f32; 2]>,
    /// Add a labelled colour bar (the field's name and the domain) to the right of the image.
    #[arg(long)]
    colorbar: bool,
    /// The PNG's background: linear R,G,B in 0..1, or transparent (a PNG with alpha).
    #[arg(long, value_parser = parse_background)]
    background: Option<topocast::render::Background>,
}

fn parse_vec3(s: &str) -> std::result::Result<[f64; 3], String> {
    parse_numbers::<3>(s, "X,Y,Z")
}

fn parse_domain(s: &str) -> std::result::Result<[f32; 2], String> {
    let [a, b] = parse_floats::<2>(s, "MIN,MAX")?;
    if !(a < b) {
        return Err(format!("{s}: MIN must be below MAX"));
    }
    Ok([a as f32, b as f32])
}

fn parse_background(s: &str) -> std::result::Result<topocast::render::Background, String> {
    if s.eq_ignore_ascii_case("transparent") {
        return Ok(topocast::render::Background::Transparent);
    }
    let c = parse_numbers::<3>(s, "R,G,B or transparent")?;
    if c.iter().any(|v| !(0.0..=1.0).contains(v)) {
        return Err(format!("{s}: each channel lies within 0..1"));
    }
    Ok(topocast::render::Background::Colour(c.map(|v| v as f32)))
}

/// Saves `img` as a PNG, with a colour bar to its right when `bar` gives
/// the table, the domain and the label.
fn save_png_with_bar(
    img: image::RgbaImage,
    bar: Option<(&[[f32; 3]], [f32; 2], &str)>,
    path: &Path,
) -> Result<()> {
    let img = match bar {
        None => img,
        Some((colours, domain, label)) => {
            let (w, h) = img.dimensions();
            let bw = (h / 3).clamp(110, 200);
            let strip = topocast::app::charts::colorbar_strip(bw, h, colours, domain, label)?;
            let mut out = image::RgbaImage::new(w + bw, h);
            image::imageops::replace(&mut out, &img, 0, 0);
            let strip = image::RgbaImage::from_raw(bw, h, strip)
                .ok_or_else(|| Error::Unsupported("colour bar buffer".into()))?;
            image::imageops::replace(&mut out, &strip, w as i64, 0);
            out
        }
    };
    img.save(path)
        .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))
}

#[derive(Args)]
struct StabilityArgs {
    /// Set sizes: ci (the test command's) or full (STABILITY.md's: 10^5 in one leaf, 10^7 particles).
    #[arg(long, value_enum, default_value_t = topocast::app::stability::Scale::Full)]
    scale: topocast::app::stability::Scale,
    /// Renders per cell: one warm-up, then the median of the rest is timed.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Writes stability.json and table.md here.
    #[arg(long, default_value = "stability")]
    out_dir: PathBuf,
    /// Only these regimes (names as in the table; default: all).
    #[arg(long, value_delimiter = ',')]
    regimes: Vec<String>,
    /// The error tolerance of tc's cells (as render's --tolerance).
    #[arg(long, value_name = "E", default_value_t = topocast::render::tc::DEFAULT_TOLERANCE, value_parser = parse_tolerance, allow_hyphen_values = true)]
    tolerance: f32,
}

/// The switches of `--method tc`, one per mechanism (Table 1's columns).
#[derive(Args, Clone)]
struct TcArgs {
    /// tc: no node cache (every ray walks the tree for its own samples).
    #[arg(long)]
    no_node_cache: bool,
    /// tc: no influence cache (particles are gathered from neighbouring nodes).
    #[arg(long)]
    no_influence_cache: bool,
    /// tc: no slab cache (each sample gathers on its own).
    #[arg(long)]
    no_slab_cache: bool,
    /// tc: no level of detail (always the finest particles).
    #[arg(long)]
    no_lod: bool,
    /// tc: levels coarser (> 0) or finer (< 0) than the slab footprint asks for.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    lod_bias: f32,
    /// tc: the error LOD and adaptive sample spacing may add to a pixel's
    /// colour and opacity (0-1). A slab samples every 2nd or 4th step where
    /// the change of the ray's samples predicts an error within what is left
    /// of E (a ray not yet in the fluid: where a surface met in the slab
    /// would fit), and reads the coarsest level, from 3 coarser than the
    /// footprint rule down to the leaves, whose nodes are filled to at least
    /// 1 - E and whose LOD particles each stand for values within E x the
    /// transfer function's domain. 0 is exact (as --no-lod); inf is the
    /// paper's footprint rule alone, every step sampled.
    #[arg(long, value_name = "E", default_value_t = topocast::render::tc::DEFAULT_TOLERANCE, value_parser = parse_tolerance, allow_hyphen_values = true)]
    tolerance: f32,
}

impl TcArgs {
    fn switches(&self) -> topocast::render::tc::TcSwitches {
        topocast::render::tc::TcSwitches {
            node_cache: !self.no_node_cache,
            influence_cache: !self.no_influence_cache,
            slab_cache: !self.no_slab_cache,
            lod: !self.no_lod,
            lod_bias: self.lod_bias,
            tolerance: self.tolerance,
        }
    }
}

#[derive(Args)]
struct SampleArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// CSV with header x,y,z.
    #[arg(long)]
    points: PathBuf,
    #[arg(long, value_enum, default_value_t = topocast::app::resample::Sampler::Reference)]
    method: topocast::app::resample::Sampler,
    /// Deepest octree level for --method tc.
    #[arg(long, default_value_t = topocast::octree::DEFAULT_MAX_DEPTH)]
    max_depth: u32,
}

#[derive(Args)]
struct SliceArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// The plane's normal: the image axes are the other two in cyclic order (z: x, y; x: y, z; y: z, x).
    #[arg(long, value_enum)]
    axis: topocast::app::resample::Axis,
    /// The plane's coordinate on --axis.
    #[arg(long, allow_hyphen_values = true)]
    at: f64,
    #[command(flatten)]
    plane: PlaneArgs,
    #[arg(long, value_enum, default_value_t = topocast::app::resample::Sampler::Bricks)]
    method: topocast::app::resample::Sampler,
    /// Deepest octree level for --method tc.
    #[arg(long, default_value_t = topocast::octree::DEFAULT_MAX_DEPTH)]
    max_depth: u32,
    #[command(flatten)]
    look: LookArgs,
}

/// The image a slice or a projection writes: its pixels and window, its
/// files and its colours.
#[derive(Args)]
struct PlaneArgs {
    /// Pixels WIDTHxHEIGHT.
    #[arg(long, default_value = "512x512", value_parser = parse_size)]
    size: (u32, u32),
    /// XMIN,XMAX,YMIN,YMAX on the image axes (default: the supports' extent, square pixels; with --periodic, the box).
    #[arg(long, value_parser = parse_window, allow_hyphen_values = true)]
    window: Option<[f64; 4]>,
    /// The values as float32 .npy, shape (HEIGHT, WIDTH), row 0 at YMIN.
    #[arg(long)]
    values: Option<PathBuf>,
    /// A PNG of the values through the transfer function's colours (YMIN at the bottom; NaN, no coverage, as the background).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Transfer-function preset for --out (its colours over the values' range, or --domain).
    #[arg(long, default_value = "viridis")]
    tf: String,
    /// Write the stats JSON here.
    #[arg(long)]
    stats: Option<PathBuf>,
}

#[derive(Args)]
struct ProjectArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// The line of sight: the image axes are the other two in cyclic order (z: x, y; x: y, z; y: z, x).
    #[arg(
        long,
        value_enum,
        required_unless_present = "view",
        conflicts_with = "view"
    )]
    axis: Option<topocast::app::resample::Axis>,
    /// Along the camera's view instead (the scene's own, or a file's three-quarter view, with the camera flags' changes): the image's x runs along the camera's right, y along its up; a projection is orthographic (--ortho or not), and --window is then in those coordinates about the target.
    #[arg(long)]
    view: bool,
    #[command(flatten)]
    camera: CameraArgs,
    #[command(flatten)]
    plane: PlaneArgs,
    /// Divide by the column's weight sum_i w_i Y_i (a line-of-sight average; NaN where no support meets the line).
    #[arg(long)]
    normalize: bool,
    /// w_i: m_i / rho_i (sph; the default where mass and density exist) or 1 (unit).
    #[arg(long, value_enum)]
    weights: Option<topocast::render::projection::Weights>,
    /// Map the values to colours on a log10 scale (zero and negative values as the background).
    #[arg(long)]
    log: bool,
    /// gpu (the uniform grid's column gather) or reference (the f64 twin).
    #[arg(long, value_enum, default_value_t = ProjectMethod::Gpu)]
    method: ProjectMethod,
    #[command(flatten)]
    look: LookArgs,
}

/// How `project` sums its columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ProjectMethod {
    /// GPU: per-pixel gather through the uniform grid of the flattened particles.
    Gpu,
    /// CPU, f64: each particle scattered over its pixels.
    Reference,
}

#[derive(Args)]
struct GridArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// Cells NXxNYxNZ.
    #[arg(long, value_parser = parse_size3)]
    size: [u32; 3],
    /// X0,X1,Y0,Y1,Z0,Z1 (default: the supports' extent).
    #[arg(long, value_parser = parse_bounds, allow_hyphen_values = true)]
    bounds: Option<[f64; 6]>,
    /// The values as float32 .npy, shape (NZ, NY, NX): C order, i along x.
    #[arg(long, required_unless_present_any = ["out", "preview"])]
    values: Option<PathBuf>,
    /// VTK XML ImageData (.vti) with one float32 point array named after the field.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the stats JSON here.
    #[arg(long)]
    stats: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = topocast::app::resample::Sampler::Bricks)]
    method: topocast::app::resample::Sampler,
    /// Deepest octree level for --method tc.
    #[arg(long, default_value_t = topocast::octree::DEFAULT_MAX_DEPTH)]
    max_depth: u32,
    /// A PNG of the grid's middle z layer (x across, y up), as slice draws it.
    #[arg(long)]
    preview: Option<PathBuf>,
    /// Transfer-function preset for --preview.
    #[arg(long, default_value = "viridis")]
    tf: String,
    #[command(flatten)]
    look: LookArgs,
}

fn parse_floats<const N: usize>(s: &str, what: &str) -> std::result::Result<[f64; N], String> {
    let a = parse_numbers::<N>(s, what)?;
    if (0..N / 2).any(|i| a[2 * i + 1] <= a[2 * i]) {
        return Err(format!("'{s}': give {what}, each max above its min"));
    }
    Ok(a)
}

/// N finite comma-separated numbers, in any order.
fn parse_numbers<const N: usize>(s: &str, what: &str) -> std::result::Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{x}' is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    let a: [f64; N] = v.try_into().map_err(|_| format!("'{s}': give {what}"))?;
    if a.iter().any(|x| !x.is_finite()) {
        return Err(format!("'{s}': give {what}, finite numbers"));
    }
    Ok(a)
}

fn parse_window(s: &str) -> std::result::Result<[f64; 4], String> {
    parse_floats::<4>(s, "XMIN,XMAX,YMIN,YMAX")
}

fn parse_bounds(s: &str) -> std::result::Result<[f64; 6], String> {
    parse_floats::<6>(s, "X0,X1,Y0,Y1,Z0,Z1")
}

fn parse_size3(s: &str) -> std::result::Result<[u32; 3], String> {
    let v: Vec<u32> = s
        .split(['x', 'X'])
        .map(|x| {
            x.trim()
                .parse::<u32>()
                .map_err(|_| format!("'{x}' is not a count"))
        })
        .collect::<std::result::Result<_, _>>()?;
    let a: [u32; 3] = v.try_into().map_err(|_| format!("'{s}' is not NXxNYxNZ"))?;
    if a.iter().any(|n| *n == 0 || *n > 2048) {
        return Err(format!("'{s}': give 1 to 2048 cells per axis"));
    }
    Ok(a)
}

#[derive(Args)]
struct TreeArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// Deepest octree level (at most 9; the paper used 8).
    #[arg(long, default_value_t = topocast::octree::DEFAULT_MAX_DEPTH)]
    max_depth: u32,
    /// Write the tree stats JSON here.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Timed builds after one warm-up build (the median is reported).
    #[arg(long, default_value_t = 1)]
    runs: usize,
}

#[derive(Args)]
struct BenchArgs {
    /// Comma-separated scene names (default: dam,fountain,tsensor, or none when --inputs is given).
    #[arg(long, value_delimiter = ',')]
    scenes: Option<Vec<String>>,
    /// Comma-separated particle files to benchmark after the scenes (any format render reads).
    #[arg(long, value_delimiter = ',')]
    inputs: Vec<PathBuf>,
    /// Support radius for --inputs files that carry none.
    #[arg(long)]
    support_radius: Option<f32>,
    /// Field of the --inputs files to render (default: each file's first).
    #[arg(long)]
    field: Option<String>,
    #[arg(long, default_value = "800x600", value_parser = parse_size)]
    size: (u32, u32),
    /// Timed runs per method (after warm-up).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    #[arg(long, default_value = "bench-out")]
    out_dir: PathBuf,
    /// Camera distances as factors of each scene's view distance; the grid runs once per
    /// distance (far cameras are where LOD engages).
    #[arg(
        long,
        default_value = "1",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    camera_distances: Vec<f64>,
    /// Draw DIR/speed-vs-accuracy.png, DIR/scaling.png and DIR/slab-sweep.png again from DIR/results.json (no runs).
    #[arg(long, value_name = "DIR")]
    replot: Option<PathBuf>,
    /// Skip the LOD-bias and step sweep (the speed-versus-accuracy chart then shows the methods only).
    #[arg(long)]
    no_tradeoff: bool,
    /// Skip the particle-count and image-size runs (the scaling chart is then empty).
    #[arg(long)]
    no_scaling: bool,
    /// Skip the slab-size sweep.
    #[arg(long)]
    no_slab_sweep: bool,
    /// Only these methods of Table 1's grid, separated by commas, as the table
    /// labels them (basic, tc, "tc --no-lod", ...); the reference always runs.
    #[arg(long, value_delimiter = ',')]
    methods: Vec<String>,
    /// The error tolerance of tc's rows (as render's --tolerance).
    #[arg(long, value_name = "E", default_value_t = topocast::render::tc::DEFAULT_TOLERANCE, value_parser = parse_tolerance, allow_hyphen_values = true)]
    tolerance: f32,
    /// Error tolerances of the trade-off sweep's curve.
    #[arg(long, value_name = "E,...", value_delimiter = ',', value_parser = parse_tolerance, default_values_t = topocast::app::bench::TOLERANCES)]
    tolerances: Vec<f32>,
    /// Particle counts of the scaling runs (random sets at --scaling-size).
    #[arg(long, value_delimiter = ',', default_values_t = topocast::app::bench::SCALING_PARTICLES)]
    scaling_particles: Vec<usize>,
    /// Image size of the particle-count scaling runs.
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    scaling_size: (u32, u32),
    /// Image sizes of the scaling runs (the first scene).
    #[arg(long, value_delimiter = ',', value_parser = parse_size, default_value = "256x256,640x480,1280x720,1920x1080")]
    scaling_sizes: Vec<(u32, u32)>,
    /// Slab edges (rays per packet side) of the slab sweep.
    #[arg(long, value_delimiter = ',', default_values_t = topocast::app::bench::SLAB_EDGES)]
    slab_edges: Vec<u32>,
    /// Slices per slab of the slab sweep.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8")]
    slab_slices: Vec<u32>,
    /// Simulate each scene to this time (s) with the GPU solver first: a frame of the running simulation.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    time: f64,
    /// Periodic boundaries for every subject (as render's --periodic): the box is --box, or a Phantom input's own.
    #[arg(long)]
    periodic: bool,
    /// The periodic box X0,X1,Y0,Y1,Z0,Z1 (with --periodic).
    #[arg(long = "box", value_parser = parse_bounds, allow_hyphen_values = true, requires = "periodic")]
    periodic_box: Option<[f64; 6]>,
    #[command(flatten)]
    camera: CameraArgs,
}

#[derive(Args)]
struct SimulateArgs {
    /// A built-in scene: dam, fountain or tsensor.
    #[arg(long)]
    scene: String,
    /// Steps to simulate.
    #[arg(long, default_value_t = 200)]
    steps: u32,
    /// Render (and write) a frame every K steps.
    #[arg(long, default_value_t = 50)]
    render_every: u32,
    /// Image size WIDTHxHEIGHT.
    #[arg(long, default_value = "800x600", value_parser = parse_size)]
    size: (u32, u32),
    #[arg(long, value_enum, default_value_t = Method::Tc)]
    method: Method,
    /// Frames (frame_0001.png, ...), particles and frames.json go here.
    #[arg(long, default_value = "sim-out")]
    out_dir: PathBuf,
    /// Also write each frame's particles (topocast binary, frame_0001.tpcs, ...).
    #[arg(long)]
    save_particles: bool,
    /// Seed of the scene's lattice jitter.
    #[arg(long, default_value_t = scenes::DEFAULT_SEED)]
    seed: u64,
    /// Time step in seconds (default: the scene's CFL step).
    #[arg(long, allow_hyphen_values = true)]
    dt: Option<f32>,
    /// Lattice spacing as a multiple of the scene's (2: an eighth of the particles).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    coarsen: f32,
    /// Camera distance as a factor of the scene's view distance.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    camera_distance: f64,
    /// First time the neighbour search through the uniform grid and through the octree on the initial particles, N runs (frames.json "neighbour_search").
    #[arg(long, default_value_t = 0, value_name = "N")]
    measure_neighbour_search: usize,
    #[command(flatten)]
    tc: TcArgs,
}

#[derive(Args)]
struct ViewArgs {
    #[command(flatten)]
    source: SourceArgs,
    /// Image size WIDTHxHEIGHT (the window adds a readout strip above it).
    #[arg(long, default_value = "640x480", value_parser = parse_size)]
    size: (u32, u32),
    #[arg(long, value_enum, default_value_t = Method::Tc)]
    method: Method,
    /// Start a built-in scene's simulation playing.
    #[arg(long)]
    play: bool,
    /// Close after this many frames (with --screenshot: the last one is saved).
    #[arg(long)]
    frames: Option<u32>,
    /// Save the last presented frame (read back from the window's swapchain image) as PNG.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// tc: the error tolerance (as render's --tolerance).
    #[arg(long, value_name = "E", default_value_t = topocast::render::tc::DEFAULT_TOLERANCE, value_parser = parse_tolerance, allow_hyphen_values = true)]
    tolerance: f32,
    #[command(flatten)]
    camera: CameraArgs,
}

#[derive(Args)]
struct OccupancyArgs {
    /// Model one kernel on this device model instead of reporting the pipelines: gtx280, gtx480, h100 or device.
    #[arg(long)]
    model: Option<String>,
    /// Threads (invocations) per block, with --model.
    #[arg(long, requires = "model")]
    threads: Option<u32>,
    /// Registers per thread, with --model (left out: occupancy ignores registers, an upper bound).
    #[arg(long)]
    registers: Option<u32>,
    /// Shared-memory bytes per block, with --model.
    #[arg(long, default_value_t = 0, requires = "model")]
    shared_bytes: u32,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// An error tolerance: a number of at least 0 (`inf` allowed).
fn parse_tolerance(s: &str) -> std::result::Result<f32, String> {
    match s.parse::<f32>() {
        Ok(e) if e >= 0.0 => Ok(e),
        _ => Err(format!(
            "{s:?} is no tolerance: give a share of the transfer function's domain, 0 or more (0: exact, inf: the footprint rule alone)"
        )),
    }
}

fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("'{w}' is not a width"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("'{h}' is not a height"))?;
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(format!("{w}x{h}: each side must lie within 1..=16384"));
    }
    Ok((w, h))
}

/// Particles plus the view that shows them.
#[derive(Clone)]
struct Loaded {
    label: String,
    particles: ParticleSet,
    field: String,
    camera: Camera,
    transfer: TransferFunction,
    /// With --periodic: the box, whose images `particles` already holds.
    periodic_box: Option<[f64; 6]>,
}

impl Loaded {
    /// Points wrapped into the periodic box (unchanged without one); whether any moved.
    fn wrap_points(&self, points: &mut [[f32; 3]]) -> bool {
        let mut moved = false;
        if let Some(b) = self.periodic_box {
            for p in points.iter_mut() {
                for a in 0..3 {
                    let (lo, len) = (b[2 * a], b[2 * a + 1] - b[2 * a]);
                    let w = (lo + (p[a] as f64 - lo).rem_euclid(len)) as f32;
                    moved |= w != p[a];
                    p[a] = w;
                }
            }
        }
        moved
    }
}

/// Eq. (1) of the loaded field at `lattice`'s points (`points`, its layout),
/// wrapped into the periodic box if there is one. The bricked sampler
/// samples the lattice as laid out; where wrapping moved points off it, tc
/// samples the wrapped points instead (said as a fallback). Returns the
/// samples and the points as sampled.
fn sample_lattice(
    loaded: &Loaded,
    source: &SourceArgs,
    method: topocast::app::resample::Sampler,
    lattice: &topocast::render::lattice::Lattice,
    mut points: Vec<[f32; 3]>,
    max_depth: u32,
) -> Result<(topocast::app::resample::Sampled, Vec<[f32; 3]>)> {
    use topocast::app::resample::{self, Sampler};
    let (_, values) = loaded.particles.select_field(Some(&loaded.field))?;
    let mut method = method;
    if loaded.wrap_points(&mut points) && method == Sampler::Bricks {
        eprintln!("fallback: points outside the periodic box were wrapped into it; sampling them through the octree (tc)");
        method = Sampler::Tc;
    }
    let sampled = resample::evaluate_lattice(
        method,
        None,
        &loaded.particles,
        values,
        lattice,
        &points,
        source.kernel,
        source.interpolant,
        max_depth,
    )?;
    Ok((sampled, points))
}

fn load_source(src: &SourceArgs) -> Result<Loaded> {
    load_source_periodic_on(src, [true; 3])
}

/// As `load_source`, with periodic images only on the axes `periodic` names
/// (a projection leaves out its line of sight).
fn load_source_periodic_on(src: &SourceArgs, periodic: [bool; 3]) -> Result<Loaded> {
    let mut loaded = load_particles(src)?;
    let factor = match (src.support_factor, src.h_means) {
        (Some(f), _) => f,
        (None, HMeans::SmoothingLength) => src.kernel.support_factor(),
        (None, HMeans::Support) => 1.0,
    };
    if !(factor.is_finite() && factor > 0.0) {
        return Err(Error::Invalid(format!(
            "--support-factor {factor}: give a positive number"
        )));
    }
    if factor != 1.0 {
        for h in loaded.particles.support.iter_mut() {
            *h = (*h as f64 * factor) as f32;
        }
        if src.scene.is_none() {
            // The default view frames the grown supports.
            loaded.camera = loaded.particles.three_quarter_view();
        }
    }
    loaded.camera = loaded.camera.moved_away(src.camera_distance)?;
    if src.periodic {
        let bounds = match (src.periodic_box, &src.input) {
            (Some(b), _) => b,
            (None, Some(path)) => std::fs::read(path)
                .ok()
                .and_then(|bytes| topocast::data::formats::phantom_box(&bytes))
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "--periodic: {} names no box; give --box X0,X1,Y0,Y1,Z0,Z1",
                        path.display()
                    ))
                })?,
            (None, None) => {
                return Err(Error::Invalid(
                    "--periodic: give --box X0,X1,Y0,Y1,Z0,Z1".into(),
                ))
            }
        };
        loaded.particles = loaded.particles.with_periodic_images(bounds, periodic)?;
        loaded.periodic_box = Some(bounds);
    }
    Ok(loaded)
}

fn load_particles(src: &SourceArgs) -> Result<Loaded> {
    if src.time != 0.0 && src.scene.is_none() {
        return Err(Error::Invalid(
            "--time simulates a built-in scene: give --scene NAME".into(),
        ));
    }
    if let Some(n) = src.random {
        if n == 0 || n > 50_000_000 {
            return Err(Error::Invalid(format!(
                "--random {n}: give 1 to 50000000 particles"
            )));
        }
        // Support radius for about 30 neighbours at this density.
        let h = 2.0 * (1.0 / n as f32).cbrt();
        let particles = scenes::random_set(n, h, h, src.seed);
        let camera = particles.three_quarter_view();
        let domain = ParticleSet::field_range(particles.field("value").unwrap_or(&[]));
        return Ok(Loaded {
            label: format!("random-{n}"),
            particles,
            field: "value".into(),
            camera,
            transfer: TransferFunction::preset("coolwarm", domain)?,
            periodic_box: None,
        });
    }
    if let Some(name) = &src.scene {
        let mut scene = scenes::by_name(name, src.seed)?;
        if src.time != 0.0 {
            let ctx = Context::new()?;
            scene = topocast::app::simulate::advance(&ctx, scene, src.time)?;
        }
        let field = src.field.clone().unwrap_or(scene.field.clone());
        scene.particles.select_field(Some(&field))?;
        return Ok(Loaded {
            label: scene.name,
            particles: scene.particles,
            field,
            camera: scene.camera,
            transfer: scene.transfer,
            periodic_box: None,
        });
    }
    let path = src
        .input
        .as_ref()
        .ok_or_else(|| Error::Invalid("give --scene NAME or --input FILE".into()))?;
    let particles = ParticleSet::load_with(
        path,
        &topocast::data::formats::LoadOptions {
            support_radius: src.support_radius,
        },
    )?;
    let (field, values) = particles.select_field(src.field.as_deref())?;
    let field = field.to_string();
    let domain = ParticleSet::field_range(values);
    let camera = particles.three_quarter_view();
    Ok(Loaded {
        label: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "input".into()),
        particles,
        field,
        camera,
        transfer: TransferFunction::preset("coolwarm", domain)?,
        periodic_box: None,
    })
}

fn render_with(
    method: Method,
    ctx: Option<&Context>,
    loaded: &Loaded,
    settings: &RenderSettings,
    switches: &topocast::render::tc::TcSwitches,
    rays_per_invocation: Option<u32>,
) -> Result<(Image, RenderReport)> {
    let (_, values) = loaded.particles.select_field(Some(&loaded.field))?;
    match method {
        Method::Reference => reference::render(&loaded.particles, values, settings),
        Method::Basic => {
            let ctx = ctx.ok_or_else(|| Error::Unsupported("no GPU context".into()))?;
            BasicRenderer::new(ctx)?.render(ctx, &loaded.particles, values, settings)
        }
        Method::Tc => {
            let ctx = ctx.ok_or_else(|| Error::Unsupported("no GPU context".into()))?;
            let mut tc = topocast::render::tc::TcRenderer::new(ctx)?;
            tc.set_rays_per_invocation(ctx, rays_per_invocation)?;
            tc.render(ctx, &loaded.particles, values, settings, switches)
        }
    }
}

fn needs_gpu(m: Method) -> bool {
    m != Method::Reference
}

/// `value` as pretty JSON text.
fn pretty_json(value: &impl serde::Serialize) -> Result<String> {
    serde_json::to_string_pretty(value).map_err(|e| Error::Invalid(e.to_string()))
}

/// `value` as pretty JSON on standard output.
fn print_json(value: &impl serde::Serialize) -> Result<()> {
    println!("{}", pretty_json(value)?);
    Ok(())
}

fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let text = pretty_json(value)?;
    // Write to a temporary file first so that a failure leaves nothing half-written.
    let tmp = path.with_extension("json.partial");
    std::fs::write(&tmp, text + "\n").map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The files of a numbered sequence `dir/prefix%d suffix` (also `%04d`), in
/// numeric order, with their numbers.
fn sequence_files(pattern: &Path) -> Result<Option<Vec<(u64, PathBuf)>>> {
    let text = pattern.to_string_lossy();
    let Some(start) = text.find('%') else {
        return Ok(None);
    };
    let Some(len) = text[start..].find('d') else {
        return Ok(None);
    };
    let width = &text[start + 1..start + len];
    if !width.chars().all(|c| c.is_ascii_digit()) {
        return Ok(None);
    }
    let (prefix, suffix) = (&text[..start], &text[start + len + 1..]);
    let prefix_path = Path::new(prefix);
    let (dir, name_prefix) = if prefix.ends_with('/') {
        (prefix_path.to_path_buf(), String::new())
    } else {
        (
            prefix_path
                .parent()
                .map(|p| p.to_path_buf())
                .unwrap_or_default(),
            prefix_path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        )
    };
    let dir_read = if dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        dir.clone()
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir_read).map_err(|e| Error::io(&dir_read, e))? {
        let entry = entry.map_err(|e| Error::io(&dir_read, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(middle) = name
            .strip_prefix(&name_prefix)
            .and_then(|r| r.strip_suffix(suffix))
        {
            if !middle.is_empty() && middle.chars().all(|c| c.is_ascii_digit()) {
                if let Ok(k) = middle.parse::<u64>() {
                    files.push((k, dir.join(&name)));
                }
            }
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(Error::Invalid(format!(
            "{text}: no file matches the sequence"
        )));
    }
    Ok(Some(files))
}

/// `pattern` with its `%d` (or `%0Nd`) replaced by `k`.
fn sequence_name(pattern: &str, k: u64) -> String {
    if let Some(start) = pattern.find('%') {
        if let Some(len) = pattern[start..].find('d') {
            let width: usize = pattern[start + 1..start + len].parse().unwrap_or(0);
            return format!(
                "{}{:0width$}{}",
                &pattern[..start],
                k,
                &pattern[start + len + 1..]
            );
        }
    }
    pattern.to_string()
}

fn cmd_render(args: RenderArgs) -> Result<()> {
    let Some(files) = args
        .source
        .input
        .as_deref()
        .map(sequence_files)
        .transpose()?
        .flatten()
    else {
        let mut loaded = load_source(&args.source)?;
        loaded.camera = args.camera.apply(loaded.camera)?;
        let Some(frames) = args.turntable else {
            return render_loaded(&args, loaded, None);
        };
        // A turntable: the view turned about its target's up axis, frame by frame.
        let pattern = numbered_out(&args.out, "turntable_%04d.png")?;
        if frames == 0 {
            return Err(Error::Invalid(
                "--turntable 0: give 1 or more frames".into(),
            ));
        }
        let (azimuth, elevation) = loaded.camera.angles();
        for k in 0..frames {
            let mut frame = loaded.clone();
            frame.camera = loaded
                .camera
                .orbit(azimuth + 360.0 * k as f64 / frames as f64, elevation)?;
            render_loaded(
                &args,
                frame,
                Some(PathBuf::from(sequence_name(&pattern, k as u64))),
            )?;
        }
        return Ok(());
    };
    // A sequence: every frame with the first frame's camera and colours.
    if args.turntable.is_some() {
        return Err(Error::Invalid(
            "--turntable turns one frame: give one file, not a sequence".into(),
        ));
    }
    let out_pattern = numbered_out(&args.out, "frame_%04d.png")?;
    let mut first: Option<(Camera, TransferFunction)> = None;
    for (k, path) in files {
        let mut source = args.source.clone();
        source.input = Some(path);
        let mut loaded = load_source(&source)?;
        match &first {
            Some((camera, transfer)) => {
                loaded.camera = *camera;
                loaded.transfer = transfer.clone();
            }
            None => {
                loaded.camera = args.camera.apply(loaded.camera)?;
                first = Some((loaded.camera, loaded.transfer.clone()))
            }
        }
        render_loaded(
            &args,
            loaded,
            Some(PathBuf::from(sequence_name(&out_pattern, k))),
        )?;
    }
    Ok(())
}

/// `--out` as a numbered pattern (`%04d`), or `default`.
fn numbered_out(out: &Option<PathBuf>, default: &str) -> Result<String> {
    let pattern = out
        .as_ref()
        .map(|p| p.to_string_lossy().into_owned())
        .unwrap_or_else(|| default.into());
    if !pattern.contains('%') {
        return Err(Error::Invalid(format!(
            "--out {pattern}: numbered frames need a pattern such as {default}"
        )));
    }
    Ok(pattern)
}

fn render_loaded(args: &RenderArgs, loaded: Loaded, out: Option<PathBuf>) -> Result<()> {
    let (width, height) = args.size;
    let mut transfer = loaded.transfer.clone();
    if let Some(d) = args.look.domain {
        transfer.domain = d;
    }
    if let Some(tf) = &args.tf {
        transfer = if Path::new(tf).exists() {
            TransferFunction::load(Path::new(tf), transfer.domain)?
        } else {
            TransferFunction::preset(tf, transfer.domain)?
        };
    }
    let mut loaded = loaded;
    let mut settings =
        RenderSettings::for_particles(&loaded.particles, loaded.camera, transfer, width, height);
    if args.min_support_pixels != 0.0 {
        loaded.particles = loaded.particles.with_min_support_pixels(
            &settings.camera,
            settings.height,
            args.min_support_pixels,
        )?;
    }
    settings.kernel = args.source.kernel;
    settings.interpolant = args.source.interpolant;
    settings = settings.with_edge(args.source.edge, &loaded.particles);
    if let Some(step) = args.step {
        settings.step = step;
    }
    settings = settings.with_mode(args.mode, args.iso);
    settings.iso_opacity = args.iso_opacity;
    settings.validate(&loaded.particles)?;
    let ctx = if needs_gpu(args.method) || args.compare_to.map(needs_gpu).unwrap_or(false) {
        Some(Context::new()?)
    } else {
        None
    };
    let device = ctx
        .as_ref()
        .map(|c| (c.info().name.clone(), c.info().driver_info.clone()))
        .unwrap_or(("CPU".into(), String::new()));
    #[cfg_attr(not(feature = "mpi"), allow(unused_mut))]
    let mut switches = args.tc.switches();
    let mut ranks_stats = None;
    #[cfg(feature = "mpi")]
    let across_ranks = RANKS.with(|r| {
        r.borrow().as_ref().map(|ranks| {
            if args.method != Method::Tc || settings.mode != RenderMode::Dvr {
                return Err(Error::Unsupported(
                    "under mpirun, render runs --method tc in dvr mode".into(),
                ));
            }
            // Exact: a tolerance's choices depend on the slabs before,
            // which another rank casts.
            switches.lod = false;
            switches.tolerance = 0.0;
            topocast::app::ranks::mpi_render::render(
                ranks,
                &loaded.particles,
                &loaded.field,
                &settings,
                &switches,
            )
        })
    });
    #[cfg(not(feature = "mpi"))]
    let across_ranks: Option<
        Result<(Image, RenderReport, Vec<topocast::render::stats::RankStats>)>,
    > = None;
    let (image, report) = match across_ranks {
        Some(result) => {
            let (image, report, stats) = result?;
            ranks_stats = Some(stats);
            (image, report)
        }
        None => render_with(
            args.method,
            ctx.as_ref(),
            &loaded,
            &settings,
            &switches,
            args.rays_per_invocation,
        )?,
    };
    let out = out
        .or_else(|| args.out.clone())
        .unwrap_or_else(|| PathBuf::from(format!("{}-{}.png", loaded.label, args.method.name())));
    let table = settings.transfer.table();
    let colours: Vec<[f32; 3]> = table.iter().map(|e| [e[0], e[1], e[2]]).collect();
    save_png_with_bar(
        image.to_rgba8_over(args.look.background.unwrap_or_default()),
        args.look.colorbar.then_some((
            colours.as_slice(),
            settings.transfer.domain,
            loaded.field.as_str(),
        )),
        &out,
    )?;
    if let Some(path) = &args.linear {
        image.save_npy(path)?;
    }
    let mut error = None;
    if let Some(other) = args.compare_to {
        let (ref_image, _) = render_with(
            other,
            ctx.as_ref(),
            &loaded,
            &settings,
            &topocast::render::tc::TcSwitches::default(),
            None,
        )?;
        if let Some(p) = &args.compare_out {
            ref_image.save_png(p)?;
        }
        error = Some(metrics::compare(&image, &ref_image)?);
    }
    let stats = RenderStats {
        method: if args.method == Method::Tc {
            switches.label()
        } else {
            args.method.name().into()
        },
        scene: loaded.label.clone(),
        particles: loaded.particles.len(),
        width,
        height,
        device: if args.method == Method::Reference {
            "CPU (reference, f64)".into()
        } else {
            device.0
        },
        driver: device.1,
        field: loaded.field.clone(),
        kernel: settings.kernel,
        interpolant: settings.interpolant,
        step: settings.step,
        mode: settings.mode,
        iso_value: (settings.mode != RenderMode::Dvr).then_some(settings.iso_value),
        rays_per_invocation: report.rays_per_invocation,
        passes: report.passes,
        timing_source: if args.method == Method::Reference {
            "CPU wall clock".into()
        } else {
            "GPU timestamps".into()
        },
        timings_ms: Timings::from_stages(&report.timings_ms),
        memory_bytes: report.memory_bytes,
        fallbacks: report.fallbacks.clone(),
        work: report.work,
        coarse_sample_share: report.work.and_then(|w| w.coarse_sample_share()),
        error,
        compared_to: args.compare_to.map(|m| m.name().to_string()),
        ranks: ranks_stats,
    };
    if let Some(p) = &args.stats {
        write_json(p, &stats)?;
    }
    print!(
        "{}: {} particles, {}x{}, method {}: build {:.2} ms, cast {:.2} ms -> {}",
        stats.scene,
        stats.particles,
        width,
        height,
        stats.method,
        stats.timings_ms.build,
        stats.timings_ms.cast,
        out.display()
    );
    if let Some(e) = &stats.error {
        print!(
            " | vs {}: rmse {:.3e}, max_abs {:.3e}, psnr {:.1} dB, {:.3}% pixels over 3% ({:.2}% of the {} covered)",
            stats.compared_to.as_deref().unwrap_or("?"),
            e.rmse,
            e.max_abs,
            e.psnr_db,
            100.0 * e.frac_pixels_over_3pct,
            100.0 * e.frac_covered_pixels_over_3pct,
            e.covered_pixels
        );
    }
    println!();
    for f in &stats.fallbacks {
        println!("fallback: {f}");
    }
    if let Some(ctx) = &ctx {
        let messages = ctx.validation_messages();
        if !messages.is_empty() {
            return Err(Error::Unsupported(format!(
                "{} Vulkan validation message(s) were reported",
                messages.len()
            )));
        }
    }
    Ok(())
}

fn cmd_sample(args: SampleArgs) -> Result<()> {
    let loaded = load_source(&args.source)?;
    let mut points = topocast::data::particles::load_points(&args.points)?;
    let _ = loaded.wrap_points(&mut points);
    let (_, values) = loaded.particles.select_field(Some(&loaded.field))?;
    let results = topocast::app::resample::evaluate(
        args.method,
        None,
        &loaded.particles,
        values,
        &points,
        args.source.kernel,
        args.source.interpolant,
        args.max_depth,
    )?
    .field;
    let mut out = String::with_capacity(results.len() * 16);
    for r in results {
        match r {
            Some(v) => out.push_str(&format!("{v:.9e}\n")),
            None => out.push_str("none\n"),
        }
    }
    print!("{out}");
    Ok(())
}

/// The stats JSON of `slice` and `grid`.
fn resample_stats(
    path: &Path,
    command: &str,
    sampled: &topocast::app::resample::Sampled,
    total_ms: f64,
) -> Result<()> {
    let covered = sampled.field.iter().filter(|v| v.is_some()).count();
    let json = serde_json::json!({
        "command": command,
        "timings_ms": { "build": sampled.build_ms, "cast": sampled.cast_ms, "total": total_ms },
        "timing_source": sampled.timing_source,
        "samples": sampled.field.len(),
        "covered_samples": covered,
        "device": sampled.device,
        "memory_bytes": sampled.memory_bytes,
        "fallbacks": Vec::<String>::new(),
    });
    std::fs::write(
        path,
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|e| Error::io(path, e))
}

/// A PNG of an image of values through preset `tf`'s colours over their
/// finite range (log10 of the positive ones with `log`), row 0 at the
/// bottom; NaN (and, with `log`, values <= 0) as the background.
fn values_png(
    path: &Path,
    field: &[f32],
    (w, h): (u32, u32),
    tf: &str,
    log: bool,
    look: &LookArgs,
    label: &str,
) -> Result<()> {
    let mapped: Vec<f32> = field
        .iter()
        .map(|v| {
            if !log {
                *v
            } else if *v > 0.0 {
                v.log10()
            } else {
                f32::NAN
            }
        })
        .collect();
    let finite: Vec<f32> = mapped.iter().copied().filter(|v| v.is_finite()).collect();
    let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let domain = match look.domain {
        Some(d) if log => {
            if !(d[0] > 0.0) {
                return Err(Error::Invalid(format!(
                    "--log --domain {},{}: a log scale needs MIN > 0",
                    d[0], d[1]
                )));
            }
            [d[0].log10(), d[1].log10()]
        }
        Some(d) => d,
        None if lo < hi => [lo, hi],
        None if lo.is_finite() => [lo - 0.5, lo + 0.5],
        None => [0.0, 1.0],
    };
    let table = TransferFunction::preset(tf, domain)?.table();
    let (bg, bg_alpha) = match look.background.unwrap_or_default() {
        topocast::render::Background::Colour(c) => (c, 255),
        topocast::render::Background::Transparent => ([0.0; 3], 0),
    };
    let srgb = topocast::render::linear_to_srgb8;
    let mut img = image::RgbaImage::new(w, h);
    for (i, v) in mapped.iter().enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        let (rgb, alpha) = if v.is_finite() {
            let u = ((v - domain[0]) / (domain[1] - domain[0])).clamp(0.0, 1.0);
            let e = table[(u * (table.len() - 1) as f32).round() as usize];
            ([e[0], e[1], e[2]], 255)
        } else {
            (bg, bg_alpha)
        };
        img.put_pixel(
            x,
            h - 1 - y,
            image::Rgba([srgb(rgb[0]), srgb(rgb[1]), srgb(rgb[2]), alpha]),
        );
    }
    let colours: Vec<[f32; 3]> = table.iter().map(|e| [e[0], e[1], e[2]]).collect();
    let label = if log {
        format!("log10 {label}")
    } else {
        label.to_string()
    };
    save_png_with_bar(
        img,
        look.colorbar
            .then_some((colours.as_slice(), domain, label.as_str())),
        path,
    )
}

/// A periodic box's faces as the window of a view along `axis`.
fn box_window(
    periodic_box: Option<[f64; 6]>,
    axis: topocast::app::resample::Axis,
) -> Option<[f64; 4]> {
    let b = periodic_box?;
    let (u, v) = axis.image_axes();
    Some([b[2 * u], b[2 * u + 1], b[2 * v], b[2 * v + 1]])
}

fn cmd_project(args: ProjectArgs) -> Result<()> {
    use topocast::render::projection::{
        project_reference, ColumnInputs, ColumnProjector, ColumnSums, ProjectionView, Weights,
    };
    let start = std::time::Instant::now();
    if args.plane.values.is_none() && args.plane.out.is_none() {
        return Err(Error::Invalid(
            "give --values FILE.npy, --out FILE.png or both".into(),
        ));
    }
    if args.camera.fov.is_some() {
        return Err(Error::Invalid(
            "project: --fov has no meaning for a projection (orthographic; --window sets its extent)"
                .into(),
        ));
    }
    let camera_changed = args.camera.change() != Default::default()
        && args.camera.change()
            != (topocast::data::camera::CameraChange {
                ortho: Some(true),
                ..Default::default()
            });
    if args.axis.is_some() && camera_changed {
        return Err(Error::Invalid(
            "project: the camera flags set the line of sight of --view; --axis projects along a box axis"
                .into(),
        ));
    }
    if args.view && args.source.periodic {
        return Err(Error::Unsupported(
            "project --view with --periodic: a column along an oblique view would cross the box's images without end; project along --axis x, y or z".into(),
        ));
    }
    let axis = args.axis.unwrap_or(topocast::app::resample::Axis::Z);
    let mut periodic = [true; 3];
    periodic[axis.index()] = false;
    let mut loaded = load_source_periodic_on(&args.source, periodic)?;
    if args.view {
        // The particles in the camera's frame about its target (x right,
        // y up, z along the view): a rigid turn, so supports and kernels
        // stay as they are, and the z projection is the view's.
        let camera = args.camera.apply(loaded.camera)?;
        let b = camera.basis()?;
        let target = glam::DVec3::from(camera.target);
        for p in loaded.particles.positions.iter_mut() {
            let d = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - target;
            *p = [
                d.dot(b.right) as f32,
                d.dot(b.up) as f32,
                d.dot(b.forward) as f32,
            ];
        }
    }
    let set = &loaded.particles;
    let field = match &args.source.field {
        Some(name) => Some(set.select_field(Some(name))?),
        None => None,
    };
    let weights = args.weights.unwrap_or(if set.volumes().is_some() {
        Weights::Sph
    } else {
        Weights::Unit
    });
    let inputs = ColumnInputs::new(set, field.map(|f| f.1), weights)?;
    let quantity = match (field, weights) {
        (Some((name, _)), _) => name.to_string(),
        (None, Weights::Sph) => "surface density".to_string(),
        (None, Weights::Unit) => "column number".to_string(),
    };
    let (w, h) = args.plane.size;
    let window = args.plane.window.unwrap_or_else(|| {
        box_window(loaded.periodic_box, axis)
            .unwrap_or_else(|| topocast::app::resample::default_window(set, axis, w, h))
    });
    let view = ProjectionView {
        axis,
        window,
        width: w,
        height: h,
    };
    let kernel = args.source.kernel;
    let (sums, build_ms, cast_ms, device, memory_bytes) = match args.method {
        ProjectMethod::Reference => {
            let t = std::time::Instant::now();
            let sums = project_reference(set, &inputs, kernel, &view);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            (sums, 0.0, ms, "cpu (f64 reference)".to_string(), 0)
        }
        ProjectMethod::Gpu => {
            let ctx = topocast::gpu::Context::new()?;
            let projector = ColumnProjector::new(&ctx)?;
            let (gpu, times) = projector.project(&ctx, set, &inputs, kernel, &view)?;
            (
                ColumnSums::from_gpu(&gpu),
                times.build_ms,
                times.cast_ms,
                ctx.info().name.clone(),
                times.memory_bytes,
            )
        }
    };
    let values = sums.values(args.normalize);
    if let Some(path) = &args.plane.values {
        topocast::data::npy::write_f32(path, &[h as usize, w as usize], &values)?;
    }
    if let Some(path) = &args.plane.out {
        values_png(
            path,
            &values,
            (w, h),
            &args.plane.tf,
            args.log,
            &args.look,
            &quantity,
        )?;
    }
    let total_ms = start.elapsed().as_secs_f64() * 1e3;
    let covered = sums.covered();
    if let Some(path) = &args.plane.stats {
        let json = serde_json::json!({
            "command": "project",
            "quantity": quantity,
            "normalized": args.normalize,
            "weights": weights,
            "kernel": kernel,
            "timings_ms": { "build": build_ms, "cast": cast_ms, "total": total_ms },
            "timing_source": if args.method == ProjectMethod::Gpu { "vulkan timestamps" } else { "wall clock" },
            "samples": values.len(),
            "covered_samples": covered,
            "device": device,
            "memory_bytes": memory_bytes,
            "fallbacks": Vec::<String>::new(),
        });
        std::fs::write(
            path,
            serde_json::to_string_pretty(&json).unwrap_or_default(),
        )
        .map_err(|e| Error::io(path, e))?;
    }
    println!(
        "{}: {} projected along {}{}, {w}x{h}, window {window:?}, {covered} covered: build {build_ms:.1} ms, columns {cast_ms:.1} ms ({:.2} M pixels/s, {device})",
        loaded.label,
        quantity,
        if args.view { "the view".to_string() } else { format!("{axis:?}") },
        if args.normalize { ", normalised" } else { "" },
        values.len() as f64 / cast_ms.max(1e-9) / 1e3,
    );
    Ok(())
}

fn cmd_slice(args: SliceArgs) -> Result<()> {
    use topocast::app::resample;
    let start = std::time::Instant::now();
    if args.plane.values.is_none() && args.plane.out.is_none() {
        return Err(Error::Invalid(
            "give --values FILE.npy, --out FILE.png or both".into(),
        ));
    }
    let loaded = load_source(&args.source)?;
    let (w, h) = args.plane.size;
    let window = args.plane.window.unwrap_or_else(|| {
        box_window(loaded.periodic_box, args.axis)
            .unwrap_or_else(|| resample::default_window(&loaded.particles, args.axis, w, h))
    });
    let points = resample::slice_points(args.axis, args.at, window, w, h);
    let lattice = topocast::render::lattice::Lattice::plane(args.axis, args.at, window, w, h);
    let (sampled, points) = sample_lattice(
        &loaded,
        &args.source,
        args.method,
        &lattice,
        points,
        args.max_depth,
    )?;
    let field = sampled.values();
    if let Some(path) = &args.plane.values {
        topocast::data::npy::write_f32(path, &[h as usize, w as usize], &field)?;
    }
    if let Some(path) = &args.plane.out {
        values_png(
            path,
            &field,
            (w, h),
            &args.plane.tf,
            false,
            &args.look,
            &loaded.field,
        )?;
    }
    let total_ms = start.elapsed().as_secs_f64() * 1e3;
    if let Some(path) = &args.plane.stats {
        resample_stats(path, "slice", &sampled, total_ms)?;
    }
    let covered = sampled.field.iter().filter(|v| v.is_some()).count();
    println!(
        "{}: slice {:?} = {} of {}, {w}x{h}, window {window:?}, {covered} covered: build {:.1} ms, sampling {:.1} ms ({:.2} M samples/s, {})",
        loaded.label, args.axis, args.at, loaded.field, sampled.build_ms, sampled.cast_ms,
        points.len() as f64 / sampled.cast_ms.max(1e-9) / 1e3, sampled.device
    );
    Ok(())
}

fn cmd_grid(args: GridArgs) -> Result<()> {
    use topocast::app::resample;
    let start = std::time::Instant::now();
    let loaded = load_source(&args.source)?;
    let bounds = args.bounds.or(loaded.periodic_box).unwrap_or_else(|| {
        let (lo, hi) = loaded.particles.support_bounds();
        [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]].map(f64::from)
    });
    let points = resample::grid_points(bounds, args.size);
    let lattice = topocast::render::lattice::Lattice::cells(bounds, args.size);
    let (sampled, points) = sample_lattice(
        &loaded,
        &args.source,
        args.method,
        &lattice,
        points,
        args.max_depth,
    )?;
    let [nx, ny, nz] = args.size.map(|n| n as usize);
    let field = sampled.values();
    if let Some(path) = &args.values {
        topocast::data::npy::write_f32(path, &[nz, ny, nx], &field)?;
    }
    if let Some(path) = &args.out {
        std::fs::write(
            path,
            resample::vti(&loaded.field, bounds, args.size, &field),
        )
        .map_err(|e| Error::io(path, e))?;
    }
    if let Some(path) = &args.preview {
        let layer = &field[(nz / 2) * nx * ny..(nz / 2 + 1) * nx * ny];
        values_png(
            path,
            layer,
            (nx as u32, ny as u32),
            &args.tf,
            false,
            &args.look,
            &loaded.field,
        )?;
    }
    let total_ms = start.elapsed().as_secs_f64() * 1e3;
    if let Some(path) = &args.stats {
        resample_stats(path, "grid", &sampled, total_ms)?;
    }
    let covered = sampled.field.iter().filter(|v| v.is_some()).count();
    println!(
        "{}: grid {nx}x{ny}x{nz} of {} in {bounds:?}, {covered} covered: build {:.1} ms, sampling {:.1} ms ({:.2} M samples/s, {})",
        loaded.label, loaded.field, sampled.build_ms, sampled.cast_ms,
        points.len() as f64 / sampled.cast_ms.max(1e-9) / 1e3, sampled.device
    );
    Ok(())
}

fn cmd_info(json: bool) -> Result<()> {
    let ctx = Context::new()?;
    let info = ctx.info();
    if json {
        print_json(info)?;
        return Ok(());
    }
    println!("adapter:            {} ({})", info.name, info.device_type);
    println!(
        "driver:             {} {}",
        info.driver_name, info.driver_info
    );
    println!("Vulkan API:         {}", info.api_version);
    println!(
        "subgroup size:      {} (min {}, max {}; full subgroups: {})",
        info.subgroup_size, info.min_subgroup_size, info.max_subgroup_size, info.full_subgroups
    );
    println!(
        "shared memory:      {} bytes per workgroup",
        info.max_shared_memory_bytes
    );
    println!(
        "workgroup:          {} invocations, counts {:?}",
        info.max_workgroup_invocations, info.max_workgroup_count
    );
    println!(
        "storage buffer:     {} bytes max range",
        info.max_storage_buffer_range
    );
    println!("push constants:     {} bytes", info.max_push_constant_bytes);
    println!(
        "timestamps:         {} (period {} ns)",
        if info.timestamps { "yes" } else { "no" },
        info.timestamp_period_ns
    );
    println!(
        "pipeline executable properties (registers): {}",
        if info.pipeline_executable_properties {
            "yes"
        } else {
            "not reported by this driver"
        }
    );
    println!(
        "validation:         {}",
        if ctx.validation_enabled() {
            "on"
        } else {
            "off (TOPOCAST_VALIDATION=1 turns it on)"
        }
    );
    Ok(())
}

fn cmd_tree(args: TreeArgs) -> Result<()> {
    let loaded = load_source(&args.source)?;
    let (_, values) = loaded.particles.select_field(Some(&loaded.field))?;
    let ctx = Context::new()?;
    let pipelines = topocast::octree::OctreePipelines::new(&ctx)?;
    let chunks = topocast::octree::chunks_for(&ctx, loaded.particles.len(), args.max_depth);
    if chunks > 1 {
        return tree_split(&args, &loaded, values, &ctx, &pipelines, chunks);
    }
    let mut built =
        topocast::octree::build_for(&ctx, &pipelines, &loaded.particles, values, args.max_depth)?;
    // Timed rebuilds on the now right-sized buffers, as every frame of a simulation would.
    let runs = pipelines.timed_rebuilds(&ctx, &mut built, args.runs)?;
    let stage_names: Vec<String> = runs[0].iter().map(|(n, _)| n.clone()).collect();
    let mut timings = serde_json::Map::new();
    let mut total = Vec::new();
    for (k, name) in stage_names.iter().enumerate() {
        let samples: Vec<f64> = runs.iter().map(|r| r[k].1).collect();
        timings.insert(
            name.clone(),
            serde_json::json!(topocast::app::bench::Spread::of(&samples).median_ms),
        );
    }
    for r in &runs {
        total.push(r.iter().map(|(_, t)| t).sum::<f64>());
    }
    timings.insert(
        "total".into(),
        serde_json::json!(topocast::app::bench::Spread::of(&total).median_ms),
    );
    let s = &built.stats;
    // The "sort" stage sorts the influence references by node key.
    let sort_ms = timings.get("sort").and_then(|v| v.as_f64()).unwrap_or(0.0);
    let sort_keys = s.influence_entries;
    let json = serde_json::json!({
        "scene": loaded.label,
        "particles": loaded.particles.len(),
        "device": ctx.info().name,
        "depth": s.depth,
        "max_depth": args.max_depth,
        "root_edge": s.root_edge,
        "nodes": s.nodes,
        "nodes_per_level": s.nodes_per_level,
        "leaf_nodes": s.leaf_nodes,
        "occupied_nodes": s.occupied_nodes,
        "influence_entries": s.influence_entries,
        "lod_particles": s.lod_particles,
        "lod_entries": s.lod_entries,
        "memory_bytes": s.memory_bytes + built.particles.bytes(),
        "bytes_per_particle": (s.memory_bytes + built.particles.bytes()) as f64 / loaded.particles.len().max(1) as f64,
        "octree_bytes": s.memory_bytes,
        "particle_bytes": built.particles.bytes(),
        "runs": runs.len(),
        "sort_keys": sort_keys,
        "sort_keys_per_s": topocast::app::bench::keys_per_s(sort_keys, sort_ms),
        "sort_digit_bits": pipelines.sort_shape().digit_bits,
        "timings_ms": timings,
    });
    if let Some(p) = &args.stats {
        write_json(p, &json)?;
    }
    print_json(&json)?;
    Ok(())
}

/// `tree` for a set too large for one octree on this device: its k-d
/// chunks (as tc renders them), each built once; the counts added up, the
/// memory of the largest chunk (they are built one after another) and of
/// all of them, the stage times of the builds added.
fn tree_split(
    args: &TreeArgs,
    loaded: &Loaded,
    values: &[f32],
    ctx: &Context,
    pipelines: &topocast::octree::OctreePipelines,
    chunks: usize,
) -> Result<()> {
    let set = &loaded.particles;
    let d = topocast::octree::split::Decomposition::new(set, chunks);
    let mut chunk_particles = Vec::with_capacity(chunks);
    let mut per_level: Vec<u32> = Vec::new();
    let (mut nodes, mut leaves, mut occupied, mut entries) = (0u64, 0u64, 0u64, 0u64);
    let (mut lod, mut lod_entries, mut depth) = (0u64, 0u64, 0u32);
    let (mut peak, mut all_bytes) = (0u64, 0u64);
    let mut timings: std::collections::BTreeMap<String, f64> = Default::default();
    for c in 0..chunks {
        let (part, part_values) = d.chunk(set, values, c);
        chunk_particles.push(part.len());
        if part.is_empty() {
            continue;
        }
        let built =
            topocast::octree::build_for(ctx, pipelines, &part, &part_values, args.max_depth)?;
        let s = &built.stats;
        depth = depth.max(s.depth);
        nodes += s.nodes as u64;
        leaves += s.leaf_nodes as u64;
        occupied += s.occupied_nodes as u64;
        entries += s.influence_entries as u64;
        lod += s.lod_particles as u64;
        lod_entries += s.lod_entries as u64;
        if per_level.len() < s.nodes_per_level.len() {
            per_level.resize(s.nodes_per_level.len(), 0);
        }
        for (l, n) in s.nodes_per_level.iter().enumerate() {
            per_level[l] += n;
        }
        let bytes = s.memory_bytes + built.particles.bytes();
        peak = peak.max(bytes);
        all_bytes += bytes;
        for (name, ms) in &built.timings_ms {
            *timings.entry(name.clone()).or_default() += ms;
        }
    }
    let total: f64 = timings.values().sum();
    timings.insert("total".into(), total);
    let held: usize = chunk_particles.iter().sum();
    let json = serde_json::json!({
        "scene": loaded.label,
        "particles": set.len(),
        "device": ctx.info().name,
        "chunks": chunks,
        "chunk_particles": chunk_particles,
        "ghosts": held.saturating_sub(set.len()),
        "depth": depth,
        "max_depth": args.max_depth,
        "nodes": nodes,
        "nodes_per_level": per_level,
        "leaf_nodes": leaves,
        "occupied_nodes": occupied,
        "influence_entries": entries,
        "lod_particles": lod,
        "lod_entries": lod_entries,
        "memory_bytes": peak,
        "memory_bytes_all_chunks": all_bytes,
        "bytes_per_particle": all_bytes as f64 / set.len().max(1) as f64,
        "runs": 1,
        "timings_ms": timings,
        "note": "split into k-d chunks, each its own octree within the device's storage-buffer bindings (tc renders them as ray segments, front to back); memory_bytes is the largest chunk's, built one after another",
    });
    if let Some(p) = &args.stats {
        write_json(p, &json)?;
    }
    print_json(&json)?;
    Ok(())
}

fn cmd_bench(args: BenchArgs) -> Result<()> {
    if let Some(dir) = &args.replot {
        topocast::app::bench::replot(dir)?;
        println!(
            "redrew {0}/speed-vs-accuracy.png, {0}/scaling.png and {0}/slab-sweep.png",
            dir.display()
        );
        return Ok(());
    }
    let ctx = Context::new()?;
    let scenes = args.scenes.unwrap_or_else(|| {
        if args.inputs.is_empty() {
            scenes::SCENES.iter().map(|s| s.to_string()).collect()
        } else {
            Vec::new()
        }
    });
    let options = topocast::app::bench::BenchOptions {
        scenes,
        width: args.size.0,
        height: args.size.1,
        runs: args.runs.max(1),
        warmup: args.warmup,
        out_dir: args.out_dir.clone(),
        camera_distances: args.camera_distances,
        tradeoff: !args.no_tradeoff,
        scaling: !args.no_scaling,
        slab_sweep: !args.no_slab_sweep,
        scaling_particles: args.scaling_particles,
        scaling_size: args.scaling_size,
        scaling_sizes: args.scaling_sizes,
        slab_edges: args.slab_edges,
        slab_slices: args.slab_slices,
        time: args.time,
        inputs: args.inputs,
        support_radius: args.support_radius,
        field: args.field,
        methods: args.methods,
        tolerance: args.tolerance,
        tolerances: args.tolerances,
        camera: args.camera.change(),
        periodic: args.periodic.then_some(args.periodic_box),
    };
    let results = topocast::app::bench::run(&ctx, &options)?;
    print!("{}", topocast::app::bench::table_markdown(&results));
    let dir = args.out_dir.display();
    println!(
        "\nwrote {dir}/results.json, {dir}/table.md, {dir}/speed-vs-accuracy.png, {dir}/scaling.png and (with the slab sweep) {dir}/slab-sweep.png"
    );
    Ok(())
}

fn cmd_simulate(args: SimulateArgs) -> Result<()> {
    let ctx = Context::new()?;
    let options = topocast::app::simulate::SimulateOptions {
        scene: args.scene.clone(),
        seed: args.seed,
        coarsen: args.coarsen,
        steps: args.steps,
        render_every: args.render_every,
        width: args.size.0,
        height: args.size.1,
        method: args.method,
        switches: args.tc.switches(),
        out_dir: Some(args.out_dir.clone()),
        save_particles: args.save_particles,
        dt: args.dt,
        camera_distance: args.camera_distance,
        neighbour_search_runs: args.measure_neighbour_search,
    };
    let frames = args.steps.div_ceil(args.render_every.max(1)) as u64;
    let progress = indicatif::ProgressBar::new(frames);
    if !std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        progress.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    progress.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames {msg} [{elapsed} < {eta}]",
        )
        .map_err(|e| Error::Invalid(e.to_string()))?,
    );
    let result = topocast::app::simulate::run(&ctx, &options, |f| {
        progress.set_message(format!(
            "step {} ({:.3} s): simulate {:.0} ms, tree {:.0} ms, cast {:.0} ms",
            f.step, f.time, f.simulate, f.tree, f.cast
        ));
        progress.inc(1);
    });
    progress.finish_and_clear();
    let result = result?;
    for f in &result.frames {
        println!(
            "frame {:>4}: step {:>5}, t = {:.4} s, {} particles: simulate {:.1} ms, tree {:.1} ms, cast {:.1} ms (max speed {:.2} m/s, compression mean {:.2} % max {:.2} %)",
            f.frame,
            f.step,
            f.time,
            f.solver.particles,
            f.simulate,
            f.tree,
            f.cast,
            f.solver.max_speed,
            100.0 * f.solver.mean_compression,
            100.0 * f.solver.max_compression
        );
    }
    if let Some(n) = &result.neighbour_search {
        println!(
            "neighbour search on {} particles (median of {}): grid build {:.1} ms + query {:.1} ms, octree build {:.1} ms + query {:.1} ms (values agree to {:.1e})",
            n.particles, n.runs, n.grid_build, n.grid_query, n.tree_build, n.tree_query, n.max_value_difference
        );
    }
    println!(
        "{} on {}: {} frames in {}/ (frames.json)",
        result.scene,
        result.device,
        result.frames.len(),
        args.out_dir.display()
    );
    let messages = ctx.validation_messages();
    if !messages.is_empty() {
        return Err(Error::Unsupported(format!(
            "{} Vulkan validation message(s) were reported",
            messages.len()
        )));
    }
    Ok(())
}

fn cmd_view(args: ViewArgs) -> Result<()> {
    if args.method == Method::Reference {
        return Err(Error::Invalid(
            "view renders on the GPU: --method tc or basic".into(),
        ));
    }
    let mut sequence = Vec::new();
    let (scene, particles, camera, transfer) = match &args.source.scene {
        Some(name) if args.source.time == 0.0 => {
            let scene = scenes::by_name(name, args.source.seed)?;
            let camera = scene.camera.moved_away(args.source.camera_distance)?;
            let transfer = scene.transfer.clone();
            (Some(scene), None, camera, transfer)
        }
        _ => {
            let mut source = args.source.clone();
            if let Some(files) = args
                .source
                .input
                .as_deref()
                .map(sequence_files)
                .transpose()?
                .flatten()
            {
                sequence = files.into_iter().map(|(_, p)| p).collect();
                source.input = sequence.first().cloned();
            }
            let loaded = load_source(&source)?;
            let camera = loaded.camera;
            let transfer = loaded.transfer.clone();
            (
                None,
                Some((loaded.label, loaded.particles, loaded.field)),
                camera,
                transfer,
            )
        }
    };
    let camera = args.camera.apply(camera)?;
    topocast::app::view::run(topocast::app::view::ViewOptions {
        scene,
        particles,
        sequence,
        support_radius: args.source.support_radius,
        camera,
        transfer,
        width: args.size.0,
        height: args.size.1,
        method: args.method,
        steps_per_frame: 2,
        play: args.play,
        frames: args.frames,
        screenshot: args.screenshot.clone(),
        tolerance: args.tolerance,
    })
}

fn cmd_occupancy(args: OccupancyArgs) -> Result<()> {
    use topocast::render::occupancy::{DeviceModel, KernelUse};
    if let Some(model) = &args.model {
        let threads = args
            .threads
            .ok_or_else(|| Error::Invalid("--model needs --threads".into()))?;
        let device = if model == "device" {
            DeviceModel::vulkan_device(Context::new()?.info())
        } else {
            DeviceModel::named(model)?
        };
        let kernel = KernelUse {
            threads,
            registers: args.registers,
            shared_bytes: args.shared_bytes,
        };
        let o = device.occupancy(&kernel)?;
        if args.json {
            let json = serde_json::json!({
                "model": device.name,
                "description": device.description,
                "threads": threads,
                "registers": args.registers,
                "shared_bytes": args.shared_bytes,
                "occupancy": o.occupancy,
                "limited_by": o.limited_by,
                "blocks_per_multiprocessor": o.blocks_per_multiprocessor,
                "active_threads": o.active_threads,
                "limits": o.limits,
                "registers_counted": o.registers_counted,
            });
            print_json(&json)?;
        } else {
            println!(
                "{}: {} threads, {} registers, {} shared bytes -> occupancy {:.4} ({} blocks of {} threads per multiprocessor), limited by {}",
                device.description,
                threads,
                args.registers.map(|r| r.to_string()).unwrap_or_else(|| "unknown".into()),
                args.shared_bytes,
                o.occupancy,
                o.blocks_per_multiprocessor,
                threads,
                o.limited_by.name()
            );
        }
        return Ok(());
    }
    let ctx = Context::new()?;
    let report = topocast::render::occupancy::pipeline_report(&ctx, args.registers)?;
    if args.json {
        print_json(&report)?;
    } else {
        print!("{}", report.text());
    }
    Ok(())
}

fn cmd_stability(args: StabilityArgs) -> Result<()> {
    let ctx = Context::new()?;
    std::fs::create_dir_all(&args.out_dir).map_err(|e| Error::io(&args.out_dir, e))?;
    let report = topocast::app::stability::run_at(
        &ctx,
        args.scale,
        args.runs.max(1),
        &args.regimes,
        args.tolerance,
        |regime, cell| {
            eprintln!(
                "{regime}: {}: {}{}",
                cell.method,
                cell.outcome.word(),
                cell.error
                    .as_ref()
                    .map(|e| format!(", rmse {:.1e}", e.rmse))
                    .unwrap_or_default()
            );
        },
    )?;
    write_json(&args.out_dir.join("stability.json"), &report)?;
    let table = report.markdown();
    let path = args.out_dir.join("table.md");
    std::fs::write(&path, &table).map_err(|e| Error::io(&path, e))?;
    println!("{table}");
    let failed = report.failures();
    if !failed.is_empty() {
        return Err(Error::Unsupported(format!(
            "{} cells wrong without a fallback: {}",
            failed.len(),
            failed
                .iter()
                .map(|c| format!("{} / {}", c.regime, c.method))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(())
}

#[cfg(feature = "mpi")]
thread_local! {
    /// MPI, under `mpirun` with more than one rank (rank 0 renders through it).
    static RANKS: std::cell::RefCell<Option<topocast::app::ranks::mpi_render::Ranks>> =
        const { std::cell::RefCell::new(None) };
}

/// How many ranks the launcher (mpirun) started this process among; 1 when
/// none did.
fn launched_ranks() -> usize {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"]
        .iter()
        .find_map(|v| std::env::var(v).ok())
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if launched_ranks() > 1 {
        if !matches!(cli.command, Command::Render(_)) {
            eprintln!("error: under mpirun only `render` runs across ranks");
            return ExitCode::FAILURE;
        }
        #[cfg(not(feature = "mpi"))]
        {
            eprintln!("error: launched by mpirun with {} ranks, but this topocast was built without the `mpi` feature (scripts/setup.sh --mpi, then cargo build --release --features mpi)", launched_ranks());
            return ExitCode::FAILURE;
        }
        #[cfg(feature = "mpi")]
        {
            let Some(ranks) = topocast::app::ranks::mpi_render::Ranks::from_launcher() else {
                eprintln!("error: MPI did not initialise");
                return ExitCode::FAILURE;
            };
            if ranks.rank() != 0 {
                // A worker: its result, or its error, goes to rank 0, which reports it.
                let code = match topocast::app::ranks::mpi_render::serve(&ranks) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(_) => ExitCode::FAILURE,
                };
                drop(ranks); // MPI_Finalize
                return code;
            }
            RANKS.with(|r| *r.borrow_mut() = Some(ranks));
        }
    }
    let result = run(cli);
    #[cfg(feature = "mpi")]
    if let Some(ranks) = RANKS.with(|r| r.borrow_mut().take()) {
        if let Err(e) = &result {
            ranks.abort_job(&e.to_string());
        }
        drop(ranks); // MPI_Finalize
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let result = match cli.command {
        Command::Render(a) => cmd_render(a),
        Command::Sample(a) => cmd_sample(a),
        Command::Slice(a) => cmd_slice(a),
        Command::Project(a) => cmd_project(a),
        Command::Grid(a) => cmd_grid(a),
        Command::Bench(a) => cmd_bench(a),
        Command::Tree(a) => cmd_tree(a),
        Command::Occupancy(a) => cmd_occupancy(a),
        Command::Simulate(a) => cmd_simulate(a),
        Command::View(a) => cmd_view(a),
        Command::Stability(a) => cmd_stability(a),
        Command::Info { json } => cmd_info(json),
    };
    // Every command: a validation message is a failure (the tests run with
    // TOPOCAST_VALIDATION=sync and rely on it).
    let messages = topocast::gpu::validation_message_count();
    let result = result.and_then(|()| {
        if messages > 0 {
            Err(Error::Unsupported(format!(
                "{messages} Vulkan validation message(s) were reported (above)"
            )))
        } else {
            Ok(())
        }
    });
    result
}
