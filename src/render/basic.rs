//! The `basic` method (`glsl/raycast/basic.comp`): one invocation per ray,
//! each sample gathering its neighbours through the uniform grid that
//! `grid.rs` rebuilds on the GPU every frame. No octree and no caches.

use super::{Image, RenderReport, RenderSettings};
use crate::data::particles::GpuParticles;
use crate::data::particles::ParticleSet;
use crate::data::transfer::TABLE_SIZE;
use crate::error::{Error, Result};
use crate::gpu::types::{BasicRay, Flags, RenderParams};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::render::grid::{GridPipelines, UniformGrid};
use ash::vk;

/// Fills the GPU's [`RenderParams`] from the settings.
pub fn render_params(settings: &RenderSettings) -> Result<RenderParams> {
    let b = settings.camera.basis()?;
    let v = |v: glam::DVec3, w: f32| [v.x as f32, v.y as f32, v.z as f32, w];
    let [lo, hi] = settings.transfer.domain;
    Ok(RenderParams {
        eye: v(b.eye, b.ortho_half_height.unwrap_or(b.tan_half_fov) as f32),
        right: v(b.right, settings.width as f32 / settings.height as f32),
        up: v(b.up, settings.step),
        forward: v(b.forward, settings.step / settings.reference_step),
        tf_domain: [
            lo,
            1.0 / (hi - lo),
            settings.ert_alpha,
            settings.edge_weight,
        ],
        image: [
            settings.width,
            settings.height,
            settings.kernel.gpu_id(),
            settings.interpolant.gpu_id(),
        ],
        limits: [
            settings.max_steps,
            TABLE_SIZE as u32,
            (settings.mode == super::RenderMode::Mip) as u32,
            b.ortho_half_height.is_some() as u32,
        ],
    })
}

/// What the flags and the pass count of a basic frame say, in words: a frame
/// that needed more than one pass took the resumable path (slower, exact).
pub fn basic_fallbacks(flags: &Flags, settings: &RenderSettings, passes: u32) -> Vec<String> {
    let mut out = super::flag_fallbacks(flags, settings);
    if passes > 1 {
        out.push(format!(
            "basic: rays resumed over {passes} passes (one pass spends at most {PASS_BUDGET} loop iterations per SIMD batch)"
        ));
    }
    out
}

/// The basic raycaster's pipelines.
pub struct BasicRenderer {
    /// The uniform-grid build that every frame runs before its cast.
    pub grid: GridPipelines,
    raycast: ComputeStage,
    sample: ComputeStage,
}

/// Per-frame buffers of one image size.
pub struct FrameTarget {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The frame's [`RenderParams`] (camera, step, transfer domain, limits).
    pub params: Buffer,
    /// The transfer table: `TABLE_SIZE` linear RGBA entries (RGBA32F texels).
    pub transfer: Buffer,
    /// The output: one linear premultiplied RGBA `[f32; 4]` per pixel, row by row.
    pub image: Buffer,
    /// The loop-bound [`Flags`] and work counters the cast raises.
    pub flags: Buffer,
}

impl FrameTarget {
    /// Allocates the buffers for a `width` x `height` image.
    pub fn new(ctx: &Context, width: u32, height: u32) -> Result<Self> {
        Ok(FrameTarget {
            width,
            height,
            params: ctx
                .storage_buffer("render params", std::mem::size_of::<RenderParams>() as u64)?,
            transfer: ctx
                .storage_buffer("transfer table", (TABLE_SIZE * 16) as u64)?
                .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
            image: ctx.storage_buffer("output image", width as u64 * height as u64 * 16)?,
            flags: ctx.storage_buffer("loop-bound flags", std::mem::size_of::<Flags>() as u64)?,
        })
    }

    /// Records the upload of camera, transfer table and cleared flags
    /// (`vkCmdUpdateBuffer`, so it can go into a host's command buffer).
    pub fn record_update(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        settings: &RenderSettings,
    ) -> Result<()> {
        let params = render_params(settings)?;
        let table = settings.transfer.table();
        unsafe {
            ctx.device()
                .cmd_update_buffer(cmd, self.params.raw(), 0, bytemuck::bytes_of(&params));
            ctx.device().cmd_update_buffer(
                cmd,
                self.transfer.raw(),
                0,
                bytemuck::cast_slice(&table),
            );
            ctx.device().cmd_update_buffer(
                cmd,
                self.flags.raw(),
                0,
                bytemuck::bytes_of(&Flags::default()),
            );
        }
        ctx.compute_barrier(cmd);
        Ok(())
    }

    /// Bytes of GPU memory the frame's buffers hold.
    pub fn bytes(&self) -> u64 {
        self.params.size() + self.transfer.size() + self.image.size() + self.flags.size()
    }

    /// Reads the output image back to the host.
    pub fn read_image(&self, ctx: &Context) -> Result<Image> {
        let bytes = ctx.read_buffer(&self.image, 0, self.width as u64 * self.height as u64 * 16)?;
        Ok(Image {
            width: self.width,
            height: self.height,
            pixels: bytemuck::cast_slice(&bytes).to_vec(),
        })
    }

    /// Reads the loop-bound flags and work counters back to the host.
    pub fn read_flags(&self, ctx: &Context) -> Result<Flags> {
        Ok(ctx.read_pod::<Flags>(&self.flags, 1)?[0])
    }
}

pub use super::{MAX_PASSES, PASS_BUDGET};
/// Passes recorded per submission.
pub const PASSES_PER_SUBMIT: u32 = 8;

/// The basic raycaster's per-frame buffers: the image and, for its resumable
/// passes, where each ray stopped and which 8x8 tiles are unfinished.
pub struct BasicTarget {
    /// The image, params, transfer table and flags of the frame.
    pub frame: FrameTarget,
    /// Per ray: [`BasicRay`] (next sample, cell, particle; partial sums).
    pub ray_state: Buffer,
    /// Per pass p: `VkDispatchIndirectCommand` (x = tiles unfinished after pass p).
    pub unfinished: Buffer,
    /// Two lists of unfinished tiles (pass p writes list p % 2).
    pub active_tiles: Buffer,
    /// Number of 8x8 tiles across and down the image (rounded up).
    pub tiles: [u32; 2],
}

impl BasicTarget {
    /// Allocates the frame and the resumable passes' state for a `width` x `height` image.
    pub fn new(ctx: &Context, width: u32, height: u32) -> Result<Self> {
        let tiles = [width.div_ceil(8), height.div_ceil(8)];
        let tile_count = tiles[0] as u64 * tiles[1] as u64;
        Ok(BasicTarget {
            frame: FrameTarget::new(ctx, width, height)?,
            ray_state: ctx.storage_buffer(
                "basic ray state",
                width as u64 * height as u64 * std::mem::size_of::<BasicRay>() as u64,
            )?,
            unfinished: ctx
                .storage_buffer("basic unfinished tiles per pass", MAX_PASSES as u64 * 16)?,
            active_tiles: ctx.storage_buffer("basic unfinished tile lists", 2 * tile_count * 4)?,
            tiles,
        })
    }

    /// Bytes of GPU memory the target holds, frame included.
    pub fn bytes(&self) -> u64 {
        self.frame.bytes()
            + self.ray_state.size()
            + self.unfinished.size()
            + self.active_tiles.size()
    }

    /// Tiles still unfinished after pass `pass` (read back).
    pub fn unfinished_after(&self, ctx: &Context, pass: u32) -> Result<u32> {
        let last = ctx.read_buffer(&self.unfinished, pass as u64 * 16, 4)?;
        Ok(bytemuck::pod_read_unaligned(&last))
    }
}

impl BasicRenderer {
    /// Creates the grid, `raycast/basic` and `field/sample_basic` pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(BasicRenderer {
            grid: GridPipelines::new(ctx)?,
            raycast: ComputeStage::new(ctx, "raycast/basic", &[])?,
            sample: ComputeStage::new(ctx, "field/sample_basic", &[])?,
        })
    }

    /// Records raycast passes `first..first + count` of a built grid into
    /// `cmd`. Pass 0 runs every 8x8 tile and writes every pixel afresh; each
    /// later pass only the tiles the pass before left unfinished (an indirect
    /// dispatch of its count), so finished tiles cost nothing.
    #[allow(clippy::too_many_arguments)]
    pub fn record_cast(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        grid: &UniformGrid,
        target: &BasicTarget,
        first: u32,
        count: u32,
    ) {
        let f = &target.frame;
        let buffers = [
            &grid.params,
            &grid.cell_start,
            &grid.cell_end,
            &grid.sorted_pos_h,
            &grid.sorted_value,
            &grid.sorted_volume,
            &grid.bounds,
            &f.params,
            &f.transfer,
            &f.image,
            &f.flags,
            &target.ray_state,
            &target.unfinished,
            &target.active_tiles,
        ];
        super::record_resumable_passes(
            ctx,
            cmd,
            &self.raycast,
            &buffers,
            &target.unfinished,
            first,
            count,
            super::FirstPass::Groups([target.tiles[0], target.tiles[1], 1]),
            |pass| vec![particles.count, pass, PASS_BUDGET, target.tiles[0]],
        );
    }

    /// Renders `particles` once: upload, grid build, cast, readback.
    ///
    /// ```no_run
    /// # fn view() -> (topocast::ParticleSet, Vec<f32>, topocast::RenderSettings) { unimplemented!() }
    /// let (set, field, settings) = view();
    /// let ctx = topocast::Context::new()?;
    /// let basic = topocast::render::basic::BasicRenderer::new(&ctx)?;
    /// let (image, _report) = basic.render(&ctx, &set, &field, &settings)?;
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn render(
        &self,
        ctx: &Context,
        particles: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
    ) -> Result<(Image, RenderReport)> {
        settings.validate(particles)?;
        settings.validate_field(particles, field)?;
        if !settings.mode.is_volume() {
            return Err(Error::Unsupported(
                "the basic raycaster renders dvr and mip only; iso and mixed modes need --method tc or reference".into(),
            ));
        }
        let gpu = GpuParticles::upload(ctx, particles, field)?;
        let grid = UniformGrid::new(ctx, gpu.count)?;
        let target = BasicTarget::new(ctx, settings.width, settings.height)?;
        let mut timer = GpuTimer::new(ctx, 8)?;
        let (stages, passes) =
            self.render_frame(ctx, &gpu, &grid, &target, settings, &mut timer)?;
        let image = super::mip_to_colour(target.frame.read_image(ctx)?, settings);
        let flags = target.frame.read_flags(ctx)?;
        let report = RenderReport {
            timings_ms: stages,
            memory_bytes: gpu.bytes() + grid.bytes() + target.bytes(),
            fallbacks: basic_fallbacks(&flags, settings, passes),
            work: Some(super::Work::from_flags(&flags)),
            rays_per_invocation: None,
            passes: Some(passes),
        };
        if image.has_non_finite() {
            return Err(Error::Unsupported(
                "the basic raycaster produced non-finite pixels; please report this input".into(),
            ));
        }
        Ok((image, report))
    }

    /// One frame on already-allocated buffers, timed stage by stage; returns
    /// the stages' GPU milliseconds and the passes the cast took.
    pub fn render_frame(
        &self,
        ctx: &Context,
        gpu: &GpuParticles,
        grid: &UniformGrid,
        target: &BasicTarget,
        settings: &RenderSettings,
        timer: &mut GpuTimer,
    ) -> Result<(Vec<(String, f64)>, u32)> {
        self.render_frame_after(ctx, gpu, grid, target, settings, timer, &mut |_, _| {})
    }

    /// As [`render_frame`](Self::render_frame), with `before` recorded into
    /// the same submission ahead of the grid build (a simulation's steps).
    /// The cast runs in passes until every ray has finished (more
    /// submissions follow when the first one's passes were not enough).
    #[allow(clippy::too_many_arguments)]
    pub fn render_frame_after(
        &self,
        ctx: &Context,
        gpu: &GpuParticles,
        grid: &UniformGrid,
        target: &BasicTarget,
        settings: &RenderSettings,
        timer: &mut GpuTimer,
        before: &mut dyn FnMut(vk::CommandBuffer, &mut GpuTimer),
    ) -> Result<(Vec<(String, f64)>, u32)> {
        ctx.submit_and_wait("basic frame", |cmd| {
            target.frame.record_update(ctx, cmd, settings)?;
            timer.begin(cmd);
            timer.mark(cmd, "start");
            before(cmd, timer);
            self.grid.record(ctx, cmd, gpu, grid);
            timer.mark(cmd, "build");
            self.record_cast(ctx, cmd, gpu, grid, target, 0, PASSES_PER_SUBMIT);
            timer.mark(cmd, "cast");
            Ok(())
        })?;
        let mut stages = timer.read()?;
        let passes = super::finish_passes(
            "the basic raycast",
            "use a larger step, a smaller image or --method tc",
            PASSES_PER_SUBMIT,
            PASSES_PER_SUBMIT,
            MAX_PASSES,
            |pass| target.unfinished_after(ctx, pass),
            |first| {
                ctx.submit_and_wait("basic passes", |cmd| {
                    timer.begin(cmd);
                    timer.mark(cmd, "start");
                    self.record_cast(ctx, cmd, gpu, grid, target, first, PASSES_PER_SUBMIT);
                    timer.mark(cmd, "cast");
                    Ok(())
                })?;
                super::add_stage_times(&mut stages, timer.read()?);
                Ok(())
            },
        )?;
        // The passes that did work: up to the first that left no tile unfinished.
        let mut ran = 1;
        while ran < passes && target.unfinished_after(ctx, ran - 1)? > 0 {
            ran += 1;
        }
        Ok((stages, ran))
    }

    /// Eq. (1) at `points` on the GPU: (numerator, denominator) per point.
    pub fn sample(
        &self,
        ctx: &Context,
        particles: &ParticleSet,
        field: &[f32],
        points: &[[f32; 3]],
        kernel: crate::Kernel,
        interpolant: crate::Interpolant,
    ) -> Result<Vec<[f32; 2]>> {
        self.sample_timed(ctx, particles, field, points, kernel, interpolant, None)
    }

    /// As [`sample`](Self::sample), with timer marks `build` (the grid) and `query` (the gather).
    #[allow(clippy::too_many_arguments)]
    pub fn sample_timed(
        &self,
        ctx: &Context,
        particles: &ParticleSet,
        field: &[f32],
        points: &[[f32; 3]],
        kernel: crate::Kernel,
        interpolant: crate::Interpolant,
        mut timer: Option<&mut GpuTimer>,
    ) -> Result<Vec<[f32; 2]>> {
        let gpu = GpuParticles::upload(ctx, particles, field)?;
        let grid = UniformGrid::new(ctx, gpu.count)?;
        let pts: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        let points_buf = ctx.upload_buffer("sample points", bytemuck::cast_slice(&pts))?;
        let out = ctx.storage_buffer("sample results", points.len() as u64 * 8)?;
        let state = ctx.storage_buffer("sample gather state", points.len() as u64 * 16)?;
        let unfinished =
            ctx.storage_buffer("sample unfinished points per pass", MAX_PASSES as u64 * 4)?;
        let n_points = points.len() as u32;
        let buffers = [
            &grid.params,
            &grid.cell_start,
            &grid.cell_end,
            &grid.sorted_pos_h,
            &grid.sorted_value,
            &grid.sorted_volume,
            &points_buf,
            &out,
            &state,
            &unfinished,
        ];
        let record_passes = |cmd: vk::CommandBuffer, first: u32| {
            for pass in first..first + PASSES_PER_SUBMIT {
                let push = [
                    gpu.count,
                    n_points,
                    kernel.gpu_id(),
                    interpolant.gpu_id(),
                    pass,
                    PASS_BUDGET,
                ];
                self.sample.dispatch(
                    cmd,
                    &buffers,
                    bytemuck::bytes_of(&push),
                    [self.sample.groups_for(n_points), 1, 1],
                );
                ctx.compute_barrier(cmd);
            }
        };
        ctx.submit_and_wait("basic sample", |cmd| {
            ctx.cmd_fill(cmd, &unfinished, 0);
            ctx.compute_barrier(cmd);
            if let Some(t) = timer.as_deref_mut() {
                t.begin(cmd);
                t.mark(cmd, "start");
            }
            self.grid.record(ctx, cmd, &gpu, &grid);
            if let Some(t) = timer.as_deref_mut() {
                t.mark(cmd, "build");
            }
            record_passes(cmd, 0);
            if let Some(t) = timer {
                t.mark(cmd, "query");
            }
            Ok(())
        })?;
        // Points in cells denser than one pass's budget go on in more passes
        // (untimed: the timed query is the first submission's).
        super::finish_passes(
            &format!("basic: the gathers at {n_points} points"),
            "use --method tc or --method reference",
            PASSES_PER_SUBMIT,
            PASSES_PER_SUBMIT,
            MAX_PASSES,
            |pass| Ok(ctx.read_pod::<u32>(&unfinished, pass as usize + 1)?[pass as usize]),
            |first| {
                ctx.submit_and_wait("basic sample passes", |cmd| {
                    record_passes(cmd, first);
                    Ok(())
                })
            },
        )?;
        ctx.read_pod::<[f32; 2]>(&out, points.len())
    }
}
