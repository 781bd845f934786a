//! Rendering: one model (`model.rs`, twin of `glsl/shared/ray.glsl`) shared by
//! every method; `reference` (CPU, f64, ground truth), `basic` (GPU, one
//! invocation per ray through a uniform grid) and `tc` (GPU, the
//! topology-cached raycaster on an octree).

pub mod basic;
pub mod grid;
pub mod lattice;
pub mod metrics;
pub mod model;
pub mod occupancy;
pub mod projection;
pub mod reference;
pub mod stats;
pub mod tc;

use crate::data::camera::Camera;
use crate::data::field::{Interpolant, Kernel};
use crate::data::particles::ParticleSet;
use crate::data::transfer::TransferFunction;
use crate::error::{Error, Result};
use std::path::Path;

/// Largest number of samples one ray may take; a ray that needs more is cut
/// there and the cut is reported (`fallbacks` in the stats).
pub const DEFAULT_MAX_STEPS: u32 = 1 << 16;
/// Default early-termination alpha: a ray is opaque, and stops, where its
/// accumulated opacity would pass it ([`RenderSettings::ert_alpha`]).
pub const DEFAULT_ERT_ALPHA: f32 = 0.99;
/// Default step along the ray, as a fraction of the mean support radius.
pub const DEFAULT_STEP_FRACTION: f64 = 0.25;

/// A rendering method (`--method`): the ground truth or one of the GPU raycasters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// CPU, float64, exact eq. (1) at every sample: the ground truth.
    Reference,
    /// GPU, one invocation per ray, uniform-grid gather, no caches.
    Basic,
    /// GPU, topology-cached: octree, node cache, influence cache, slab cache, LOD.
    Tc,
}

impl Method {
    /// The method's name as the command line and the reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Method::Reference => "reference",
            Method::Basic => "basic",
            Method::Tc => "tc",
        }
    }
}

/// Everything that defines an image, identical for every method.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RenderSettings {
    /// Image width in pixels (1..=16384).
    pub width: u32,
    /// Image height in pixels (1..=16384).
    pub height: u32,
    /// The pinhole camera the rays start from.
    pub camera: Camera,
    /// Maps the field's value at a sample to colour and opacity.
    pub transfer: TransferFunction,
    /// The smoothing kernel W of eq. (1).
    pub kernel: Kernel,
    /// How the weighted particle values combine (Shepard's eq. (1) or SPH).
    pub interpolant: Interpolant,
    /// Distance between samples along a ray; samples lie at t = k * step.
    pub step: f32,
    /// Step at which the transfer function's opacities hold as given.
    pub reference_step: f32,
    /// Early ray termination (default [`DEFAULT_ERT_ALPHA`]), from 0.5 to 1:
    /// past 2 ert - 1 a ray's opacity climbs twice as fast, reaches 1 where
    /// it would pass ert, and the ray stops there. So the cut is continuous:
    /// no sample is ever half in. 1 turns it off.
    pub ert_alpha: f32,
    /// The most samples one ray may take (default [`DEFAULT_MAX_STEPS`]); a
    /// longer ray is cut there and the cut reported.
    pub max_steps: u32,
    /// Kernel-weight sum at which a sample reaches full opacity; below it the
    /// opacity fades smoothly to zero (the free surface). 0 gives the hard
    /// edge of plain eq. (1), where opacity jumps at the last support.
    pub edge_weight: f32,
    /// Direct volume rendering, a shaded isosurface, or both.
    pub mode: RenderMode,
    /// The isosurface's field value (iso and mixed modes).
    pub iso_value: f32,
    /// The isosurface's opacity in mixed mode (iso mode draws it opaque).
    pub iso_opacity: f32,
}

/// What a ray shows (section 6): the volume, an isosurface, or both.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum RenderMode {
    /// Direct volume rendering of eq. (1) through the transfer function.
    #[default]
    Dvr,
    /// The isosurface at `--iso`, opaque, shaded with the field's gradient.
    Iso,
    /// Volume rendering with the shaded isosurface composited in.
    Mixed,
    /// Maximum intensity projection: the largest covered value of eq. (1)
    /// along the ray, opaque in the transfer function's colour there (yt's
    /// and ParaView's MIP views); exact (no LOD, every step sampled).
    Mip,
}

impl RenderMode {
    /// The shaders' code: 0 dvr, 1 iso, 2 mixed. MIP runs dvr's code, whose
    /// compositing keeps the maximum instead (`RenderParams.limits.z` 1).
    pub fn code(self) -> u32 {
        match self {
            RenderMode::Dvr | RenderMode::Mip => 0,
            RenderMode::Iso => 1,
            RenderMode::Mixed => 2,
        }
    }

    /// Whether rays march as dvr's do (each on its own, packets not overlapping).
    pub fn is_volume(self) -> bool {
        matches!(self, RenderMode::Dvr | RenderMode::Mip)
    }
}

/// Default isosurface opacity in mixed mode.
pub const DEFAULT_ISO_OPACITY: f32 = 0.7;

/// Default edge fade: full opacity from half the peak weight of one particle
/// of mean support, i.e. only the outermost half-support of a free surface fades.
pub const DEFAULT_EDGE_FRACTION: f64 = 0.5;

/// Which surface model to use at the fluid's edge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Edge {
    /// Opacity fades with the weight sum near the free surface (continuous).
    #[default]
    Soft,
    /// Plain eq. (1): any covered sample is fully shaded (a hard shell).
    Hard,
}

impl RenderSettings {
    /// Defaults for a particle set: step a quarter of the mean support radius.
    ///
    /// ```
    /// use topocast::{ParticleSet, RenderSettings, TransferFunction};
    /// let set = ParticleSet {
    ///     positions: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]],
    ///     support: vec![0.2, 0.2],
    ///     fields: vec![("rho".into(), vec![1000.0, 1010.0])],
    /// };
    /// let tf = TransferFunction::preset("coolwarm", [1000.0, 1010.0])?;
    /// let settings = RenderSettings::for_particles(&set, set.three_quarter_view(), tf, 320, 240);
    /// settings.validate(&set)?;
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn for_particles(
        particles: &ParticleSet,
        camera: Camera,
        transfer: TransferFunction,
        width: u32,
        height: u32,
    ) -> Self {
        let h = particles.mean_support();
        let step = (h * DEFAULT_STEP_FRACTION).max(1e-12) as f32;
        let edge_weight = if h > 0.0 {
            (DEFAULT_EDGE_FRACTION * Kernel::default().weight(0.0, h)) as f32
        } else {
            0.0
        };
        RenderSettings {
            width,
            height,
            camera,
            kernel: Kernel::default(),
            interpolant: Interpolant::default(),
            step,
            reference_step: step,
            ert_alpha: DEFAULT_ERT_ALPHA,
            max_steps: DEFAULT_MAX_STEPS,
            edge_weight,
            mode: RenderMode::Dvr,
            iso_value: 0.5 * (transfer.domain[0] + transfer.domain[1]),
            iso_opacity: DEFAULT_ISO_OPACITY,
            transfer,
        }
    }

    /// Renders `mode`; the isosurface at `iso` (default: the middle of the transfer domain).
    pub fn with_mode(mut self, mode: RenderMode, iso: Option<f32>) -> Self {
        self.mode = mode;
        if let Some(v) = iso {
            self.iso_value = v;
        }
        self
    }

    /// Distance between neighbouring rays at unit distance from the eye: the
    /// spacing of iso gradients' lateral differences and of the LOD footprint
    /// is t times it. An orthographic camera's rays lie a constant
    /// [`RenderSettings::pixel_footprint`] apart instead.
    pub fn pixel_angle(&self) -> f64 {
        2.0 * (self.camera.fov_y_deg.to_radians() * 0.5).tan() / self.height as f64
    }

    /// How far apart neighbouring rays lie at distance t along them.
    pub fn pixel_footprint(&self, t: f64) -> f64 {
        match self.camera.basis() {
            Ok(b) => b.pixel_footprint(t, self.height),
            Err(_) => t * self.pixel_angle(),
        }
    }

    /// Switches between the soft (default) and the hard edge.
    pub fn with_edge(mut self, edge: Edge, particles: &ParticleSet) -> Self {
        let h = particles.mean_support();
        self.edge_weight = match edge {
            Edge::Hard => 0.0,
            Edge::Soft if h > 0.0 => (DEFAULT_EDGE_FRACTION * self.kernel.weight(0.0, h)) as f32,
            Edge::Soft => 0.0,
        };
        self
    }

    /// Refuses settings no method can render: an image side outside 1..=16384,
    /// a non-positive step, an early-termination alpha outside 0.5..=1, the
    /// SPH interpolant without volumes, a non-finite
    /// iso value or an iso opacity outside 0..=1, or a degenerate camera.
    pub fn validate(&self, particles: &ParticleSet) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(Error::Invalid(format!(
                "image size {}x{} must lie within 1..=16384 on each side",
                self.width, self.height
            )));
        }
        if !(self.step.is_finite()
            && self.step > 0.0
            && self.reference_step.is_finite()
            && self.reference_step > 0.0)
        {
            return Err(Error::Invalid(format!(
                "step {} and reference step {} must be positive",
                self.step, self.reference_step
            )));
        }
        if !(0.5..=1.0).contains(&self.ert_alpha) {
            return Err(Error::Invalid(format!(
                "early-termination alpha {} must lie within 0.5..=1",
                self.ert_alpha
            )));
        }
        if self.interpolant == Interpolant::Sph
            && particles.volumes().is_none()
            && !particles.is_empty()
        {
            return Err(Error::Invalid(
                "the SPH interpolant needs 'mass' and 'density' fields; these particles lack them (use --interpolant shepard)".into(),
            ));
        }
        if !(self.iso_value.is_finite() && (0.0..=1.0).contains(&self.iso_opacity)) {
            return Err(Error::Invalid(format!(
                "iso value {} must be finite and iso opacity {} within 0..=1",
                self.iso_value, self.iso_opacity
            )));
        }
        self.camera.basis()?;
        Ok(())
    }

    /// Refuses a field whose eq. (1) sums could overflow f32 on the GPU
    /// (they would come out Inf or NaN): no particle's largest term (its
    /// kernel weight at distance 0 times |value|, times its volume for the
    /// SPH interpolant, and the weight itself) times the particle count may
    /// reach 1e37.
    pub fn validate_field(&self, particles: &ParticleSet, field: &[f32]) -> Result<()> {
        let volumes = if self.interpolant == Interpolant::Sph {
            particles.volumes()
        } else {
            None
        };
        let mut worst = (0f64, 0usize);
        for (i, (h, q)) in particles.support.iter().zip(field).enumerate() {
            let w = self.kernel.weight(0.0, *h as f64);
            let v = volumes.as_ref().map(|v| v[i] as f64).unwrap_or(1.0);
            let term = w * ((*q as f64).abs() * v).max(1.0);
            if term > worst.0 {
                worst = (term, i);
            }
        }
        let bound = worst.0 * particles.len() as f64;
        if !(bound < 1e37) {
            let i = worst.1;
            return Err(Error::Invalid(format!(
                "particle {i}: its support {:e} and value {:e} give kernel terms up to {:.1e}, and {} such sums overflow f32 on the GPU; rescale the field or the length unit (positions and h in a unit where h is near 1)",
                particles.support[i],
                field[i],
                worst.0,
                particles.len()
            )));
        }
        Ok(())
    }
}

/// Linear, premultiplied RGBA in `[0, 1]`, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` RGBA pixels, row by row from the top.
    pub pixels: Vec<[f32; 4]>,
}

/// Background the PNG output composites over (linear RGB).
pub const BACKGROUND: [f32; 3] = [0.02, 0.02, 0.03];

/// The sRGB encoding of a linear channel, clamped to `[0, 1]` (what
/// `glsl/embed/present.comp` and `Image::to_rgba8` (feature `png`) write).
pub fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A GPU frame's MIP accumulators as colours (the shaders keep the maximum,
/// the host maps it as the reference does); other modes pass unchanged.
pub(crate) fn mip_to_colour(mut image: Image, settings: &RenderSettings) -> Image {
    if settings.mode != RenderMode::Mip {
        return image;
    }
    let table = settings.transfer.table();
    let [lo, hi] = settings.transfer.domain;
    let shading = model::Shading {
        table: &table,
        domain_lo: lo as f64,
        inv_range: 1.0 / (hi as f64 - lo as f64),
        opacity_exponent: 1.0,
        edge_weight: 0.0,
        ert_alpha: 1.0,
    };
    for p in image.pixels.iter_mut() {
        *p = shading.mip_colour(*p);
    }
    image
}

/// What a PNG composites the image over (`--background`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Background {
    /// An opaque linear RGB colour.
    Colour([f32; 3]),
    /// Nothing: the PNG keeps the image's alpha (colour un-premultiplied).
    Transparent,
}

impl Default for Background {
    fn default() -> Self {
        Background::Colour(BACKGROUND)
    }
}

impl Image {
    /// Whether any pixel's channel is NaN or infinite (a broken render).
    pub fn has_non_finite(&self) -> bool {
        self.pixels.iter().any(|p| p.iter().any(|c| !c.is_finite()))
    }

    /// 8-bit sRGB, composited over [`BACKGROUND`].
    #[cfg(feature = "png")]
    pub fn to_rgba8(&self) -> image::RgbaImage {
        self.to_rgba8_over(Background::default())
    }

    /// 8-bit sRGB over `background`; transparent keeps the alpha, with the
    /// colour divided by it (PNG's alpha is straight, not premultiplied).
    #[cfg(feature = "png")]
    pub fn to_rgba8_over(&self, background: Background) -> image::RgbaImage {
        let mut out = image::RgbaImage::new(self.width, self.height);
        for (i, px) in out.pixels_mut().enumerate() {
            let p = self.pixels[i];
            *px = match background {
                Background::Colour(bg) => {
                    let [r, g, b] = [0, 1, 2].map(|k| linear_to_srgb8(p[k] + (1.0 - p[3]) * bg[k]));
                    image::Rgba([r, g, b, 255])
                }
                Background::Transparent => {
                    let a = p[3].clamp(0.0, 1.0);
                    let inv = if a > 0.0 { 1.0 / a } else { 0.0 };
                    let [r, g, b] = [0, 1, 2].map(|k| linear_to_srgb8(p[k] * inv));
                    image::Rgba([r, g, b, (a * 255.0).round() as u8])
                }
            };
        }
        out
    }

    /// Writes the linear premultiplied RGBA as a float32 `.npy` of shape
    /// (height, width, 4).
    pub fn save_npy(&self, path: &Path) -> Result<()> {
        let values: Vec<f32> = self.pixels.iter().flatten().copied().collect();
        crate::data::npy::write_f32(
            path,
            &[self.height as usize, self.width as usize, 4],
            &values,
        )
    }

    /// Writes [`Image::to_rgba8`] as a PNG.
    #[cfg(feature = "png")]
    pub fn save_png(&self, path: &Path) -> Result<()> {
        self.to_rgba8()
            .save(path)
            .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))
    }
}

/// What a render produced besides the image.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RenderReport {
    /// GPU milliseconds per stage (grid build, cast), from timestamps; wall
    /// time for the CPU reference.
    pub timings_ms: Vec<(String, f64)>,
    /// Paths taken because an assumption failed (a ray cut at the step bound, ...).
    pub fallbacks: Vec<String>,
    /// Bytes of GPU memory the render's buffers held (particles, tree or grid,
    /// target); 0 for the CPU reference.
    pub memory_bytes: u64,
    /// The cast's work counters, summed over the frame (GPU methods).
    pub work: Option<Work>,
    /// tc: rays each invocation of the cast carried.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_per_invocation: Option<u32>,
    /// GPU methods: dispatches the cast took. Each pass runs what the one
    /// before left unfinished (tc's packets, basic's rays; one stops once it
    /// has spent [`PASS_BUDGET`]), so passes beyond the first measure how far
    /// the costliest packets run past the others.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub passes: Option<u32>,
}

/// Indices of the work counters in `Flags::work_lo`/`work_hi`
/// (`glsl/shared/work.glsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkCounter {
    /// `WORK_CANDIDATE_TESTS`: (sample, particle) distance tests.
    CandidateTests = 0,
    /// `WORK_USEFUL_PAIRS`: tests inside the particle's support.
    UsefulPairs = 1,
    /// `WORK_KERNEL_EVALUATIONS`: kernel evaluations executed (every lane's
    /// samples of each slice its subgroup runs).
    KernelEvaluations = 2,
    /// `WORK_BARRIERS`: workgroup barriers executed, per workgroup.
    Barriers = 3,
    /// `WORK_REFERENCES_READ`: list entries read (influence references, grid
    /// cells' particles).
    ReferencesRead = 4,
    /// `WORK_SAMPLES`: ray samples evaluated.
    Samples = 5,
    /// `WORK_NODE_CACHE_FILLS`: tc's node-cache fills (walks, corners, ancestors).
    NodeCacheFills = 6,
    /// `WORK_COARSE_SAMPLES`: tc's samples at a level coarser than the leaves
    /// (LOD) or in a slab 2 or 4 steps apart.
    CoarseSamples = 7,
}

/// Work a cast did, counted on the GPU and summed over the frame: what a
/// run on lavapipe says of any device. `candidate_tests / useful_pairs` is
/// how many (sample, particle) distance tests a method spends per pair that
/// contributes to eq. (1).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Work {
    /// (sample, particle) distance tests.
    pub candidate_tests: u64,
    /// Those within the particle's support (a nonzero kernel weight).
    pub useful_pairs: u64,
    /// Kernel evaluations executed: every lane's samples of each slice its
    /// subgroup runs, so this can exceed the useful pairs.
    pub kernel_evaluations: u64,
    /// Workgroup barriers executed, summed over workgroups.
    pub barriers: u64,
    /// List entries read: influence references (tc), grid cells' particles (basic).
    pub references_read: u64,
    /// Ray samples evaluated.
    pub samples: u64,
    /// tc: node-cache fills.
    pub node_cache_fills: u64,
    /// tc: samples at a level coarser than the leaves (LOD particles) or in
    /// a slab 2 or 4 steps apart (adaptive spacing); `coarse_sample_share` is
    /// their share of `samples`.
    #[serde(default)]
    pub coarse_samples: u64,
}

impl Work {
    /// The counts of two casts added (a split render's chunks).
    pub fn add(&self, other: &Work) -> Work {
        Work {
            candidate_tests: self.candidate_tests + other.candidate_tests,
            useful_pairs: self.useful_pairs + other.useful_pairs,
            kernel_evaluations: self.kernel_evaluations + other.kernel_evaluations,
            barriers: self.barriers + other.barriers,
            references_read: self.references_read + other.references_read,
            samples: self.samples + other.samples,
            node_cache_fills: self.node_cache_fills + other.node_cache_fills,
            coarse_samples: self.coarse_samples + other.coarse_samples,
        }
    }

    /// Joins the counters' low and high words in `flags` into 64-bit counts.
    pub fn from_flags(flags: &crate::gpu::types::Flags) -> Self {
        let get = |c: WorkCounter| {
            let i = c as usize;
            (flags.work_hi[i] as u64) << 32 | flags.work_lo[i] as u64
        };
        Work {
            candidate_tests: get(WorkCounter::CandidateTests),
            useful_pairs: get(WorkCounter::UsefulPairs),
            kernel_evaluations: get(WorkCounter::KernelEvaluations),
            barriers: get(WorkCounter::Barriers),
            references_read: get(WorkCounter::ReferencesRead),
            samples: get(WorkCounter::Samples),
            node_cache_fills: get(WorkCounter::NodeCacheFills),
            coarse_samples: get(WorkCounter::CoarseSamples),
        }
    }

    /// The share of samples taken at a coarser level or spacing (None without samples).
    pub fn coarse_sample_share(&self) -> Option<f64> {
        (self.samples > 0).then(|| self.coarse_samples as f64 / self.samples as f64)
    }

    /// Candidate tests per useful pair (None without useful pairs).
    pub fn tests_per_useful_pair(&self) -> Option<f64> {
        (self.useful_pairs > 0).then(|| self.candidate_tests as f64 / self.useful_pairs as f64)
    }
}

/// Loop iterations one pass of a resumable cast (tc's packets, basic's rays
/// and sample points) may spend per SIMD batch: well below the 65535 at which
/// lavapipe (llvmpipe) ends a shader's loops (basic with 48000 was caught by
/// its canary on two regimes of the stability suite).
pub const PASS_BUDGET: u32 = 16_000;
/// The most passes one frame may take: the bound that keeps any input from
/// running forever.
pub const MAX_PASSES: u32 = 4096;

/// How a resumable cast's pass 0 is dispatched.
pub(crate) enum FirstPass {
    /// These workgroups.
    Groups([u32; 3]),
    /// The `VkDispatchIndirectCommand` at this byte offset of `unfinished`.
    Indirect(u64),
}

/// Records passes `first..first + count` of a resumable cast into `cmd`.
/// `unfinished` holds per pass a `VkDispatchIndirectCommand` (and a pad
/// word) that the pass's shader counts its unfinished work groups into; they
/// are reset here. Pass 0 dispatches as `first_pass` says; each later pass
/// dispatches what the pass before left (indirect), so finished work costs
/// nothing. `push(pass)` gives each pass's push constants.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_resumable_passes(
    ctx: &crate::gpu::Context,
    cmd: ash::vk::CommandBuffer,
    stage: &crate::gpu::ComputeStage,
    buffers: &[&crate::gpu::Buffer],
    unfinished: &crate::gpu::Buffer,
    first: u32,
    count: u32,
    first_pass: FirstPass,
    push: impl Fn(u32) -> Vec<u32>,
) {
    let reset: Vec<[u32; 4]> = (0..count).map(|_| [0, 1, 1, 0]).collect();
    unsafe {
        ctx.device().cmd_update_buffer(
            cmd,
            unfinished.raw(),
            first as u64 * 16,
            bytemuck::cast_slice(&reset),
        )
    };
    ctx.compute_barrier(cmd);
    for pass in first..first + count {
        let constants = push(pass);
        let bytes: &[u8] = bytemuck::cast_slice(&constants);
        if pass == 0 {
            match first_pass {
                FirstPass::Groups(groups) => stage.dispatch(cmd, buffers, bytes, groups),
                FirstPass::Indirect(offset) => {
                    stage.dispatch_indirect(cmd, buffers, bytes, unfinished, offset)
                }
            }
        } else {
            stage.dispatch_indirect(cmd, buffers, bytes, unfinished, (pass as u64 - 1) * 16);
        }
        ctx.compute_barrier(cmd);
    }
}

/// The host side of a resumable cast (tc's packets, basic's rays, basic's
/// sample points): a first submission recorded passes `0..first`; while the
/// last recorded pass left work (`left_after(pass)`, read back), `submit(p)`
/// records and submits `per_submit` more from pass p, at most `max` in all,
/// so that no input runs forever. Returns the passes recorded.
pub(crate) fn finish_passes(
    what: &str,
    advice: &str,
    first: u32,
    per_submit: u32,
    max: u32,
    mut left_after: impl FnMut(u32) -> Result<u32>,
    mut submit: impl FnMut(u32) -> Result<()>,
) -> Result<u32> {
    let mut passes = first;
    loop {
        let left = left_after(passes - 1)?;
        if left == 0 {
            return Ok(passes);
        }
        if passes >= max {
            return Err(Error::Unsupported(format!(
                "{what} did not finish within {max} passes ({left} left); {advice}"
            )));
        }
        submit(passes)?;
        passes += per_submit;
    }
}

/// Adds a later submission's stage times to the first's.
pub(crate) fn add_stage_times(stages: &mut [(String, f64)], more: Vec<(String, f64)>) {
    for (name, ms) in more {
        if let Some(entry) = stages.iter_mut().find(|(n, _)| *n == name) {
            entry.1 += ms;
        }
    }
}

/// What the loop-bound flags say, in words.
pub fn flag_fallbacks(flags: &crate::gpu::types::Flags, settings: &RenderSettings) -> Vec<String> {
    let mut out = Vec::new();
    if flags.ray_steps_exceeded > 0 {
        out.push(format!(
            "{} rays cut at {} samples",
            flags.ray_steps_exceeded, settings.max_steps
        ));
    }
    if flags.gather_exceeded > 0 {
        out.push(format!(
            "{} slabs whose nodes did not fit the node cache were gathered per sample",
            flags.gather_exceeded
        ));
    }
    if flags.walk_exceeded > 0 {
        out.push(format!(
            "{} tree walks hit their bound and restarted from the root",
            flags.walk_exceeded
        ));
    }
    if flags.lod_slabs > 0 {
        out.push(format!(
            "{} slabs rendered from LOD particles (a coarser level where 8-pixel slabs outgrow the leaves: an approximation, see STABILITY.md; --no-lod is exact)",
            flags.lod_slabs
        ));
    }
    if flags.spaced_slabs > 0 {
        out.push(format!(
            "{} slabs sampled 2 or 4 steps apart (adaptive spacing, within --tolerance: an approximation; --tolerance 0 or --no-lod is exact)",
            flags.spaced_slabs
        ));
    }
    if flags.slab_loop_exceeded > 0 {
        out.push(format!(
            "{} rays or slabs needed more loop iterations than one dispatch allows (lavapipe cuts every loop after 65535); their pixels may be wrong",
            flags.slab_loop_exceeded
        ));
    }
    out
}

/// [`linear_to_srgb`] as an 8-bit channel.
pub fn linear_to_srgb8(c: f32) -> u8 {
    (linear_to_srgb(c) * 255.0).round() as u8
}
