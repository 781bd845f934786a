//! Embedding the tc raycaster in a host's Vulkan engine: the host owns the
//! instance, device, queue, its particle buffers and its storage image;
//! topocast records the octree build and the cast into the host's command
//! buffer and writes the host's image. docs/embedding.md lists what the host
//! enables, the barriers it places, the state topocast overwrites and who
//! frees what; `examples/embed/` is a whole host.

use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::{ComputeStage, Context, GpuTimer};
use crate::octree::{self, Octree};
use crate::render::tc::{SlabShape, TcRenderer, TcSwitches, TcTarget, NO_RAY_LIMIT};
use crate::render::RenderSettings;
use ash::vk;

/// The host's particles: `count` records in two buffers it created (usage
/// `STORAGE_BUFFER | UNIFORM_TEXEL_BUFFER`: the cast reads them as uniform
/// texel buffers), keeps alive and fills itself.
#[derive(Clone, Copy, Debug)]
pub struct HostParticles {
    /// `count` x vec4 (std430): position xyz and support radius h (> 0).
    pub pos_h: vk::Buffer,
    /// `count` x f32: the field to render.
    pub value: vk::Buffer,
    /// Particles in both buffers (at least one).
    pub count: u32,
}

/// The format of the host's output image, chosen per recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OutputFormat {
    /// `R8G8B8A8_UNORM`: composited over topocast's background and encoded
    /// as sRGB, alpha 1 (what `topocast render` writes to PNG).
    #[default]
    Srgb8,
    /// `R16G16B16A16_SFLOAT`: linear colour premultiplied by opacity, no
    /// background, for the host to blend over its scene
    /// (`ONE, ONE_MINUS_SRC_ALPHA`).
    LinearF16,
}

impl OutputFormat {
    /// The Vulkan format of the storage image the host passes.
    pub fn vk_format(self) -> vk::Format {
        match self {
            OutputFormat::Srgb8 => vk::Format::R8G8B8A8_UNORM,
            OutputFormat::LinearF16 => vk::Format::R16G16B16A16_SFLOAT,
        }
    }
}

/// The host's opaque depth: rays end where its geometry is.
#[derive(Clone, Copy, Debug)]
pub struct HostDepth {
    /// A view of the depth aspect of a single-sampled depth image of the
    /// renderer's size, any depth format the device samples (usage
    /// `SAMPLED`), in `layout` when the recorded commands run.
    pub view: vk::ImageView,
    /// Its layout: `DEPTH_STENCIL_READ_ONLY_OPTIMAL`,
    /// `DEPTH_READ_ONLY_OPTIMAL`, `SHADER_READ_ONLY_OPTIMAL` or `GENERAL`.
    pub layout: vk::ImageLayout,
    /// The host's projection x view for the renderer's camera, to Vulkan
    /// clip space (y down, depth 0..1 or reversed).
    pub view_projection: glam::Mat4,
    /// The depth where nothing opaque was drawn (the clear value: 1, or 0
    /// with reversed depth): those pixels do not limit their rays.
    pub far_depth: f32,
}

/// Where [`EmbeddedTc::record_to`] writes: the host's image, its format and,
/// optionally, the depth that ends the rays.
#[derive(Clone, Copy, Debug)]
pub struct HostTarget<'a> {
    /// A `width x height` storage image view of `format`, in `GENERAL` layout.
    pub image: vk::ImageView,
    /// What is written into `image`.
    pub format: OutputFormat,
    /// The host's opaque depth, or `None` for rays through the whole volume.
    pub depth: Option<&'a HostDepth>,
}

/// CPU twin of `glsl/embed/depth_limit.comp`: per pixel (row by row), the
/// distance from `eye` to the point the host's depth puts behind the
/// pixel's centre, [`NO_RAY_LIMIT`] where the depth is `far_depth`.
///
/// ```
/// let vp = glam::Mat4::perspective_rh(0.7, 1.0, 0.1, 10.0)
///     * glam::Mat4::look_at_rh(glam::Vec3::Z * 4.0, glam::Vec3::ZERO, glam::Vec3::Y);
/// let limits = topocast::embed::depth_limit(&[1.0, 0.5], 2, 1, vp, [0.0, 0.0, 4.0], 1.0);
/// assert_eq!(limits[0], topocast::render::tc::NO_RAY_LIMIT); // nothing drawn there
/// assert!(limits[1] > 0.1 && limits[1] < 10.0);
/// ```
pub fn depth_limit(
    depth: &[f32],
    width: u32,
    height: u32,
    view_projection: glam::Mat4,
    eye: [f64; 3],
    far_depth: f32,
) -> Vec<f32> {
    let inverse = view_projection.as_dmat4().inverse();
    let eye = glam::DVec3::from(eye);
    (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| {
            let d = depth[(y * width + x) as usize];
            if d == far_depth {
                return NO_RAY_LIMIT;
            }
            let ndc = glam::DVec4::new(
                2.0 * (x as f64 + 0.5) / width as f64 - 1.0,
                2.0 * (y as f64 + 0.5) / height as f64 - 1.0,
                d as f64,
                1.0,
            );
            let world = inverse * ndc;
            if world.w == 0.0 {
                return NO_RAY_LIMIT;
            }
            (world.truncate() / world.w).distance(eye) as f32
        })
        .collect()
}

/// tc over a host's particles into a host's image, recorded into the host's
/// command buffers.
pub struct EmbeddedTc {
    tc: TcRenderer,
    particles: GpuParticles,
    tree: Octree,
    target: TcTarget,
    defaults: ComputeStage,
    present: ComputeStage,
    present_linear: ComputeStage,
    depth_limit: ComputeStage,
    width: u32,
    height: u32,
    passes: u32,
}

/// Records `embed/present.comp`: `frame`'s pixels as sRGB into `image` (a
/// storage image view of the frame's size in `GENERAL` layout).
pub(crate) fn record_present(
    present: &ComputeStage,
    cmd: vk::CommandBuffer,
    frame: &crate::render::basic::FrameTarget,
    image: vk::ImageView,
) {
    // (embed/present_linear.comp has the same interface, for rgba16f.)
    let (w, h) = (frame.width, frame.height);
    present.dispatch_with_image(
        cmd,
        &[&frame.image],
        image,
        bytemuck::bytes_of(&[w, h]),
        [w.div_ceil(8), h.div_ceil(8), 1],
    );
}

/// Passes [`EmbeddedTc::record`] records: each later one dispatches only the
/// packets the one before left unfinished (none once all are done).
pub const EMBED_PASSES: u32 = 64;

impl EmbeddedTc {
    /// Wraps the host's buffers, allocates topocast's own (octree, frame, the
    /// particles' volume and LOD weight) and sizes the octree with one build,
    /// submitted once to the context's queue (the only submission topocast
    /// makes; `record` never submits).
    ///
    /// ```no_run
    /// use topocast::embed::{EmbeddedTc, HostParticles};
    /// # fn engine() -> (topocast::Context, ash::vk::Buffer, ash::vk::Buffer, u32) { unimplemented!() }
    /// // The host's context (Context::from_raw) and its two particle buffers.
    /// let (ctx, pos_h, value, count) = engine();
    /// let renderer = EmbeddedTc::new(&ctx, &HostParticles { pos_h, value, count }, 1280, 720)?;
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn new(ctx: &Context, host: &HostParticles, width: u32, height: u32) -> Result<Self> {
        if host.count == 0 {
            return Err(Error::Invalid("the host gave no particles".into()));
        }
        let n = host.count as u64;
        let particles = GpuParticles::new(
            host.count,
            ctx.wrap_buffer(host.pos_h, n * 16, "host particles pos_h"),
            ctx.wrap_buffer(host.value, n * 4, "host particles value"),
            ctx.storage_buffer("embedded particles volume", n * 4)?,
            ctx.storage_buffer("embedded particles LOD weight", n * 4)?,
        )?;
        let tc = TcRenderer::new(ctx)?;
        let defaults = ComputeStage::new(ctx, "embed/defaults", &[])?;
        let present = ComputeStage::new(ctx, "embed/present", &[])?;
        let present_linear = ComputeStage::new(ctx, "embed/present_linear", &[])?;
        let depth_limit = ComputeStage::new(ctx, "embed/depth_limit", &[])?;
        let mut tree = Octree::new(
            ctx,
            octree::Capacities::initial(host.count, octree::DEFAULT_MAX_DEPTH),
        )?;
        ctx.submit_and_wait("embedded particle defaults", |cmd| {
            defaults.dispatch(
                cmd,
                &[&particles.pos_h, &particles.volume, &particles.mass],
                bytemuck::bytes_of(&host.count),
                [defaults.groups_for(host.count), 1, 1],
            );
            Ok(())
        })?;
        let mut timer = GpuTimer::new(ctx, 16)?;
        let stats = tc.octree.build(ctx, &particles, &mut tree, &mut timer)?;
        let fitted = tree
            .capacities
            .fitted(&tree.read_counters(ctx)?, stats.depth);
        if tree.capacities.oversized(&fitted) {
            tree = Octree::new(ctx, fitted)?;
            tc.octree.build(ctx, &particles, &mut tree, &mut timer)?;
        }
        let mut target = TcTarget::new(
            ctx,
            width,
            height,
            SlabShape::default().edge,
            crate::render::RenderMode::Dvr,
        )?;
        target.limit_rays_per_pixel(ctx)?;
        Ok(EmbeddedTc {
            tc,
            particles,
            tree,
            target,
            defaults,
            present,
            present_linear,
            depth_limit,
            width,
            height,
            passes: EMBED_PASSES,
        })
    }

    /// Records the frame into the host's `cmd`: the particles' defaults, the
    /// octree build, the cast, and its sRGB encoding into `image` (a
    /// `width x height` `R8G8B8A8_UNORM` storage image view in `GENERAL`
    /// layout). The host's writes to its particle buffers must be visible to
    /// compute shader reads before (a barrier); topocast's image writes are
    /// made visible by the host's barrier after. `settings` must be for this
    /// size, in dvr mode.
    ///
    /// ```no_run
    /// use topocast::render::tc::TcSwitches;
    /// # fn engine() -> (topocast::Context, topocast::embed::EmbeddedTc, topocast::RenderSettings,
    /// #     ash::vk::CommandBuffer, ash::vk::ImageView) { unimplemented!() }
    /// let (ctx, mut renderer, settings, cmd, image_view) = engine();
    /// loop {
    ///     renderer.record(&ctx, cmd, &settings, &TcSwitches::default(), image_view)?;
    ///     // ... the host submits cmd and waits for it ...
    ///     if renderer.frame_complete(&ctx)? {
    ///         break; // the image is whole; else record the frame again
    ///     }
    /// }
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        settings: &RenderSettings,
        switches: &TcSwitches,
        image: vk::ImageView,
    ) -> Result<()> {
        let target = HostTarget {
            image,
            format: OutputFormat::Srgb8,
            depth: None,
        };
        self.record_to(ctx, cmd, settings, switches, &target)
    }

    /// As [`EmbeddedTc::record`], into `target`: its image in its format
    /// and, with `target.depth`, every ray ended at the host's opaque depth
    /// (no sample at or beyond it). The host's depth writes must be visible
    /// to compute shader reads before (a barrier, and the depth image in
    /// `depth.layout`); `depth.view_projection` must be the host's camera
    /// for `settings.camera`.
    ///
    /// ```no_run
    /// use topocast::embed::{EmbeddedTc, HostDepth, HostTarget, OutputFormat};
    /// use topocast::render::tc::TcSwitches;
    /// # fn engine() -> (topocast::Context, EmbeddedTc, topocast::RenderSettings, ash::vk::CommandBuffer,
    /// #     ash::vk::ImageView, ash::vk::ImageView, glam::Mat4) { unimplemented!() }
    /// let (ctx, renderer, settings, cmd, volume_view, depth_view, view_projection) = engine();
    /// let depth = HostDepth {
    ///     view: depth_view,
    ///     layout: ash::vk::ImageLayout::DEPTH_STENCIL_READ_ONLY_OPTIMAL,
    ///     view_projection, // the engine's projection * view for settings.camera
    ///     far_depth: 1.0,
    /// };
    /// let target = HostTarget { image: volume_view, format: OutputFormat::LinearF16, depth: Some(&depth) };
    /// renderer.record_to(&ctx, cmd, &settings, &TcSwitches::default(), &target)?;
    /// // ... submit cmd, then blend the rgba16f image with ONE, ONE_MINUS_SRC_ALPHA.
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn record_to(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        settings: &RenderSettings,
        switches: &TcSwitches,
        target: &HostTarget,
    ) -> Result<()> {
        if settings.mode != crate::render::RenderMode::Dvr {
            return Err(Error::Unsupported(format!(
                "the embedding renders dvr, not {:?}",
                settings.mode
            )));
        }
        if settings.width != self.width || settings.height != self.height {
            return Err(Error::Invalid(format!(
                "settings for {}x{}, the renderer was made for {}x{}",
                settings.width, settings.height, self.width, self.height
            )));
        }
        if settings.camera.ortho && target.depth.is_some() {
            // (The depth limit is a distance from the eye, a perspective camera's.)
            return Err(Error::Unsupported(
                "a host depth image needs a perspective camera: the ray limits are distances from the eye".into(),
            ));
        }
        let stage = self.tc.variant(
            ctx,
            switches,
            settings.mode,
            settings.kernel,
            settings.interpolant,
            settings.camera.ortho,
            self.tree.entry_copies,
            settings.width as u64 * settings.height as u64,
        )?;
        self.tc
            .record_frame_setup(ctx, cmd, &self.target, settings, switches)?;
        match target.depth {
            Some(depth) => {
                let inverse = depth.view_projection.as_dmat4().inverse().as_mat4();
                let eye = settings.camera.position;
                let mut push: Vec<f32> = inverse.to_cols_array().to_vec();
                push.extend([eye[0] as f32, eye[1] as f32, eye[2] as f32, depth.far_depth]);
                let mut bytes = bytemuck::cast_slice::<f32, u8>(&push).to_vec();
                bytes.extend(bytemuck::bytes_of(&[self.width, self.height]));
                // buffers[i] is binding i: binding 0 is the depth image, so
                // the first entry is a placeholder that is never bound.
                self.depth_limit.dispatch_with_sampled_image(
                    cmd,
                    &[&self.target.ray_limit, &self.target.ray_limit],
                    depth.view,
                    depth.layout,
                    &bytes,
                    [self.width.div_ceil(8), self.height.div_ceil(8), 1],
                );
            }
            None => ctx.cmd_fill(cmd, &self.target.ray_limit, NO_RAY_LIMIT.to_bits()),
        }
        self.defaults.dispatch(
            cmd,
            &[
                &self.particles.pos_h,
                &self.particles.volume,
                &self.particles.mass,
            ],
            bytemuck::bytes_of(&self.particles.count),
            [self.defaults.groups_for(self.particles.count), 1, 1],
        );
        ctx.compute_barrier(cmd);
        self.tc
            .octree
            .record(ctx, cmd, &self.particles, &self.tree, None);
        self.tc.record_cast(
            ctx,
            cmd,
            &self.particles,
            &self.tree,
            &self.target,
            &stage,
            0,
            self.passes,
        );
        let present = match target.format {
            OutputFormat::Srgb8 => &self.present,
            OutputFormat::LinearF16 => &self.present_linear,
        };
        record_present(present, cmd, &self.target.frame, target.image);
        Ok(())
    }

    /// The ray limits of the last recorded frame, row by row (what
    /// `embed/depth_limit.comp` wrote; [`depth_limit`] is its twin). Reads
    /// back through the context's queue, after the host's submission completed.
    pub fn ray_limits(&self, ctx: &Context) -> Result<Vec<f32>> {
        let bytes = ctx.read_buffer(
            &self.target.ray_limit,
            0,
            self.width as u64 * self.height as u64 * 4,
        )?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// After the host's submission has completed: whether the frame is whole
    /// (every packet finished within the recorded passes, and the octree fit
    /// its buffers). When not, the buffers have grown or the host should
    /// record again; the image is then not to be shown.
    pub fn frame_complete(&mut self, ctx: &Context) -> Result<bool> {
        if self.tree.grow_if_overflowed(ctx)? {
            return Ok(false);
        }
        let last = ctx.read_buffer(&self.target.unfinished, (self.passes as u64 - 1) * 16, 4)?;
        let left: u32 = bytemuck::pod_read_unaligned(&last);
        if left > 0 {
            self.passes = (2 * self.passes).min(crate::render::tc::MAX_PASSES);
            return Ok(false);
        }
        Ok(true)
    }

    /// GPU memory topocast holds for this renderer (not the host's buffers).
    pub fn bytes(&self) -> u64 {
        self.particles.volume.size()
            + self.particles.mass.size()
            + self.tree.bytes()
            + self.target.bytes()
    }
}
