//! The `basic` method (`glsl/raycast/basic.comp`): one invocation per ray,
//! each sample gathering its neighbours through the uniform grid that
//! `grid.rs` rebuilds on the GPU every frame. No octree and no caches.

use super::{Image, RenderReport, RenderSettings};
use crate::error::{Error, Result};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::gpu_types::{Flags, RenderParams};
use crate::grid::{GpuParticles, GridPipelines, UniformGrid};
use crate::particles::ParticleSet;
use crate::transfer::TABLE_SIZE;
use ash::vk;

/// Fills the GPU's [`RenderParams`] from the settings.
pub fn render_params(settings: &RenderSettings) -> Result<RenderParams> {
    let b = settings.camera.basis()?;
    let v = |v: glam::DVec3, w: f32| [v.x as f32, v.y as f32, v.z as f32, w];
    let [lo, hi] = settings.transfer.domain;
    Ok(RenderParams {
        eye: v(b.eye, b.tan_half_fov as f32),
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
        limits: [settings.max_steps, TABLE_SIZE as u32, 0, 0],
    })
}

/// The basic raycaster's pipelines.
pub struct BasicRenderer {
    pub grid: GridPipelines,
    raycast: ComputeStage,
    sample: ComputeStage,
}

/// Per-frame buffers of one image size.
pub struct FrameTarget {
    pub width: u32,
    pub height: u32,
    pub params: Buffer,
    pub transfer: Buffer,
    pub image: Buffer,
    pub flags: Buffer,
}

impl FrameTarget {
    pub fn new(ctx: &Context, width: u32, height: u32) -> Result<Self> {
        Ok(FrameTarget {
            width,
            height,
            params: ctx
                .storage_buffer("render params", std::mem::size_of::<RenderParams>() as u64)?,
            transfer: ctx.storage_buffer("transfer table", (TABLE_SIZE * 16) as u64)?,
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

    pub fn bytes(&self) -> u64 {
        self.params.size() + self.transfer.size() + self.image.size() + self.flags.size()
    }

    pub fn read_image(&self, ctx: &Context) -> Result<Image> {
        let bytes = ctx.read_buffer(&self.image, 0, self.width as u64 * self.height as u64 * 16)?;
        Ok(Image {
            width: self.width,
            height: self.height,
            pixels: bytemuck::cast_slice(&bytes).to_vec(),
        })
    }

    pub fn read_flags(&self, ctx: &Context) -> Result<Flags> {
        Ok(ctx.read_pod::<Flags>(&self.flags, 1)?[0])
    }
}

impl BasicRenderer {
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(BasicRenderer {
            grid: GridPipelines::new(ctx)?,
            raycast: ComputeStage::new(ctx, "raycast/basic", &[])?,
            sample: ComputeStage::new(ctx, "field/sample_basic", &[])?,
        })
    }

    /// Records the raycast of a built grid into `target`.
    pub fn record_cast(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        grid: &UniformGrid,
        target: &FrameTarget,
    ) {
        let groups = [target.width.div_ceil(8), target.height.div_ceil(8), 1];
        self.raycast.dispatch(
            cmd,
            &[
                &grid.params,
                &grid.cell_start,
                &grid.cell_end,
                &grid.sorted_pos_h,
                &grid.sorted_value,
                &grid.sorted_volume,
                &grid.bounds,
                &target.params,
                &target.transfer,
                &target.image,
                &target.flags,
            ],
            bytemuck::bytes_of(&particles.count),
            groups,
        );
        ctx.compute_barrier(cmd);
    }

    /// Records the grid build over `gpu` and the cast into `target` (which
    /// `FrameTarget::record_update` has set up) into the caller's `cmd`.
    pub fn record_frame(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        gpu: &GpuParticles,
        grid: &UniformGrid,
        target: &FrameTarget,
    ) {
        self.grid.record(ctx, cmd, gpu, grid);
        self.record_cast(ctx, cmd, gpu, grid, target);
    }

    /// Renders `particles` once: upload, grid build, cast, readback.
    pub fn render(
        &self,
        ctx: &Context,
        particles: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
    ) -> Result<(Image, RenderReport)> {
        settings.validate(particles)?;
        if settings.mode != super::RenderMode::Dvr {
            return Err(Error::Unsupported(
                "the basic raycaster renders dvr only; iso and mixed modes need --method tc or reference".into(),
            ));
        }
        let gpu = GpuParticles::upload(ctx, particles, field)?;
        let grid = UniformGrid::new(ctx, gpu.count)?;
        let target = FrameTarget::new(ctx, settings.width, settings.height)?;
        let mut timer = GpuTimer::new(ctx, 8)?;
        self.render_frame(ctx, &gpu, &grid, &target, settings, &mut timer)?;
        let image = target.read_image(ctx)?;
        let flags = target.read_flags(ctx)?;
        let report = RenderReport {
            timings_ms: timer.read()?,
            memory_bytes: gpu.bytes() + grid.bytes() + target.bytes(),
            fallbacks: super::flag_fallbacks(&flags, settings),
        };
        if image.has_non_finite() {
            return Err(Error::Unsupported(
                "the basic raycaster produced non-finite pixels; please report this input".into(),
            ));
        }
        Ok((image, report))
    }

    /// One frame on already-allocated buffers, timed stage by stage.
    pub fn render_frame(
        &self,
        ctx: &Context,
        gpu: &GpuParticles,
        grid: &UniformGrid,
        target: &FrameTarget,
        settings: &RenderSettings,
        timer: &mut GpuTimer,
    ) -> Result<()> {
        self.render_frame_after(ctx, gpu, grid, target, settings, timer, &mut |_, _| {})
    }

    /// As [`render_frame`](Self::render_frame), with `before` recorded into
    /// the same submission ahead of the grid build (a simulation's steps).
    #[allow(clippy::too_many_arguments)]
    pub fn render_frame_after(
        &self,
        ctx: &Context,
        gpu: &GpuParticles,
        grid: &UniformGrid,
        target: &FrameTarget,
        settings: &RenderSettings,
        timer: &mut GpuTimer,
        before: &mut dyn FnMut(vk::CommandBuffer, &mut GpuTimer),
    ) -> Result<()> {
        ctx.submit_and_wait("basic frame", |cmd| {
            target.record_update(ctx, cmd, settings)?;
            timer.begin(cmd);
            timer.mark(cmd, "start");
            before(cmd, timer);
            self.grid.record(ctx, cmd, gpu, grid);
            timer.mark(cmd, "build");
            self.record_cast(ctx, cmd, gpu, grid, target);
            timer.mark(cmd, "cast");
            Ok(())
        })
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
        let n_points = points.len() as u32;
        ctx.submit_and_wait("basic sample", |cmd| {
            if let Some(t) = timer.as_deref_mut() {
                t.begin(cmd);
                t.mark(cmd, "start");
            }
            self.grid.record(ctx, cmd, &gpu, &grid);
            if let Some(t) = timer.as_deref_mut() {
                t.mark(cmd, "build");
            }
            let push = [gpu.count, n_points, kernel.gpu_id(), interpolant.gpu_id()];
            self.sample.dispatch(
                cmd,
                &[
                    &grid.params,
                    &grid.cell_start,
                    &grid.cell_end,
                    &grid.sorted_pos_h,
                    &grid.sorted_value,
                    &grid.sorted_volume,
                    &points_buf,
                    &out,
                ],
                bytemuck::bytes_of(&push),
                [self.sample.groups_for(n_points), 1, 1],
            );
            if let Some(t) = timer.as_deref_mut() {
                t.mark(cmd, "query");
            }
            Ok(())
        })?;
        ctx.read_pod::<[f32; 2]>(&out, points.len())
    }
}
