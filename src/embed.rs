//! Embedding the tc raycaster in a host's Vulkan engine: the host owns the
//! instance, device, queue, its particle buffers and its storage image;
//! topocast records the octree build and the cast into the host's command
//! buffer and writes the host's image. docs/embedding.md lists what the host
//! enables, the barriers it places, the state topocast overwrites and who
//! frees what; `examples/embed.rs` is a whole host.

use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::{ComputeStage, Context, GpuTimer};
use crate::octree::{self, Octree};
use crate::render::tc::{SlabShape, TcRenderer, TcSwitches, TcTarget};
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
    pub count: u32,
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
        let target = TcTarget::new(
            ctx,
            width,
            height,
            SlabShape::default().edge,
            crate::render::RenderMode::Dvr,
        )?;
        Ok(EmbeddedTc {
            tc,
            particles,
            tree,
            target,
            defaults,
            present,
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
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        settings: &RenderSettings,
        switches: &TcSwitches,
        image: vk::ImageView,
    ) -> Result<()> {
        if settings.width != self.width || settings.height != self.height {
            return Err(Error::Invalid(format!(
                "settings for {}x{}, the renderer was made for {}x{}",
                settings.width, settings.height, self.width, self.height
            )));
        }
        let stage = self.tc.variant(
            ctx,
            switches,
            settings.mode,
            settings.kernel,
            settings.interpolant,
            self.tree.entry_copies,
            settings.width as u64 * settings.height as u64,
        )?;
        self.tc
            .record_frame_setup(ctx, cmd, &self.target, settings, switches)?;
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
        record_present(&self.present, cmd, &self.target.frame, image);
        Ok(())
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
