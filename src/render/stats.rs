//! The stats JSON every method writes (`--stats FILE.json`).

use crate::render::metrics::ImageError;
use serde::Serialize;
use std::collections::BTreeMap;

/// The `timings_ms` object: stage times in milliseconds.
#[derive(Clone, Debug, Serialize)]
pub struct Timings {
    /// Milliseconds of the `build` stage(s): the acceleration structure (grid or octree).
    pub build: f64,
    /// Milliseconds of the `cast` stage(s): the ray cast itself.
    pub cast: f64,
    /// Milliseconds of all measured stages together.
    pub total: f64,
    /// Every measured stage, by name.
    pub stages: BTreeMap<String, f64>,
}

/// The whole stats JSON of one render: what was rendered, how, how fast, how well.
#[derive(Clone, Debug, Serialize)]
pub struct RenderStats {
    /// The method's label: `reference`, `basic`, or `tc` with its switches
    /// (`tc --no-lod`, ...).
    pub method: String,
    /// The input's label (file or scene name).
    pub scene: String,
    /// Number of particles rendered.
    pub particles: usize,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The GPU's name, or `CPU (reference, f64)` for the reference.
    pub device: String,
    /// The GPU driver's info string (empty when no GPU was opened).
    pub driver: String,
    /// Name of the rendered scalar field.
    pub field: String,
    /// The smoothing kernel, kebab-case (`wendland-c2`, `cubic-spline`).
    pub kernel: crate::Kernel,
    /// The interpolant, kebab-case (`shepard`, `sph`).
    pub interpolant: crate::Interpolant,
    /// Distance between samples along a ray, in world units.
    pub step: f32,
    /// The render mode, kebab-case (`dvr`, `iso`, `mixed`).
    pub mode: crate::render::RenderMode,
    /// The isosurface's field value; absent in `dvr` mode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iso_value: Option<f32>,
    /// tc: rays each invocation of the cast carried.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_per_invocation: Option<u32>,
    /// GPU methods: dispatches the cast took (passes beyond the first run
    /// only what the pass before left unfinished).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub passes: Option<u32>,
    /// Where the times come from: GPU timestamps or CPU wall clock.
    pub timing_source: String,
    /// Stage times in milliseconds.
    pub timings_ms: Timings,
    /// GPU memory the method's buffers take, in bytes (0 for the CPU reference).
    pub memory_bytes: u64,
    /// Paths taken because an assumption failed, in words (rays cut, LOD slabs, ...).
    pub fallbacks: Vec<String>,
    /// The GPU cast's work counters (tc and basic), summed over the frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub work: Option<crate::render::Work>,
    /// tc: the share of samples taken at a coarser level or spacing
    /// (`work.coarse_samples / work.samples`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coarse_sample_share: Option<f64>,
    /// With `--compare-to`: the image's error against that method's image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<ImageError>,
    /// With `--compare-to`: the name of the method `error` is measured against.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compared_to: Option<String>,
    /// Under `mpirun`: what each rank did (src/app/ranks.rs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranks: Option<Vec<RankStats>>,
}

/// What one rank did (`--stats`: `ranks`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RankStats {
    /// The rank.
    pub rank: usize,
    /// Its place in the visibility order (0: in front).
    pub order: usize,
    /// Particles it held: its own and its ghosts.
    pub particles: usize,
    /// Of them, ghosts (owned by another rank).
    pub ghosts: usize,
    /// Its octree build, ms (GPU timestamps).
    pub build_ms: f64,
    /// Its cast of its segments, ms (GPU timestamps).
    pub cast_ms: f64,
    /// Time it waited for the opacity of the ranks in front, ms (wall clock).
    pub wait_ms: f64,
    /// Compositing on rank 0: summing the ranks' images, ms (wall clock).
    pub composite_ms: f64,
    /// Bytes it sent: its particles (rank 0), its opacity image, its result.
    pub bytes_sent: u64,
    /// Its device.
    pub device: String,
    /// Its fallbacks (approximations and exact slow paths), as render reports them.
    pub fallbacks: Vec<String>,
}

/// Milliseconds of the stages named `name` in a (name, ms) list (0 if none).
pub fn stage_ms(stages: &[(String, f64)], name: &str) -> f64 {
    stages
        .iter()
        .filter(|(n, _)| n == name)
        .map(|(_, t)| t)
        .sum()
}

impl Timings {
    /// Timings of a (name, ms) stage list: `build` and `cast` summed by name, `total`
    /// over all, and every stage in `stages` (a repeated name keeps its last time).
    pub fn from_stages(stages: &[(String, f64)]) -> Self {
        let get = |name: &str| stage_ms(stages, name);
        let map: BTreeMap<String, f64> = stages.iter().cloned().collect();
        Timings {
            build: get("build"),
            cast: get("cast"),
            total: stages.iter().map(|(_, t)| t).sum(),
            stages: map,
        }
    }
}
