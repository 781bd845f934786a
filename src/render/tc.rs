//! The `tc` method: the topology-cached raycaster (`glsl/raycast/tc.comp`) on
//! the octree that `octree/` rebuilds on the GPU every frame. One switch per
//! mechanism, each removing exactly that one (Table 1's columns).

use super::basic::FrameTarget;
use super::{Image, RenderReport, RenderSettings};
use crate::error::{Error, Result};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::gpu_types::TcParams;
use crate::grid::GpuParticles;
use crate::octree::{self, Octree, OctreePipelines};
use crate::particles::ParticleSet;
use ash::vk;

/// Which of the paper's mechanisms are on.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TcSwitches {
    pub node_cache: bool,
    pub influence_cache: bool,
    pub slab_cache: bool,
    pub lod: bool,
    /// Levels coarser (> 0) or finer (< 0) than the slab's footprint asks for.
    pub lod_bias: f32,
}

impl Default for TcSwitches {
    fn default() -> Self {
        TcSwitches {
            node_cache: true,
            influence_cache: true,
            slab_cache: true,
            lod: true,
            lod_bias: 0.0,
        }
    }
}

impl TcSwitches {
    /// The method's name as Table 1 spells it: `tc`, `tc --no-node-cache`, ...
    pub fn label(&self) -> String {
        let mut s = String::from("tc");
        for (on, name) in [
            (self.node_cache, "--no-node-cache"),
            (self.influence_cache, "--no-influence-cache"),
            (self.slab_cache, "--no-slab-cache"),
            (self.lod, "--no-lod"),
        ] {
            if !on {
                s.push(' ');
                s.push_str(name);
            }
        }
        if self.lod && self.lod_bias != 0.0 {
            s.push_str(&format!(" --lod-bias {}", self.lod_bias));
        }
        s
    }
}

/// Slab shape: rays per packet edge and slices per slab (specialization constants).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SlabShape {
    pub edge: u32,
    pub slices: u32,
}

impl Default for SlabShape {
    fn default() -> Self {
        SlabShape { edge: 8, slices: 3 }
    }
}

/// Node-cache slots of the two pipeline variants: the influence cache needs
/// the slab's 8 nodes and a few ancestors; without it every level's
/// 27-neighbourhood is cached.
pub const NODE_CACHE_SLOTS: u32 = 16;
pub const NODE_CACHE_SLOTS_NO_INFLUENCE: u32 = 64;

pub struct TcRenderer {
    pub octree: OctreePipelines,
    raycast: ComputeStage,
    raycast_no_influence: ComputeStage,
    pub shape: SlabShape,
}

/// Loop iterations one pass of the raycast may spend per SIMD batch: below
/// the 65535 at which lavapipe (llvmpipe) ends every loop of a shader.
pub const PASS_BUDGET: u32 = 16_000;
/// Passes recorded per submission, and the most a frame may take (the bound
/// that keeps any input from running forever).
pub const PASSES_PER_SUBMIT: u32 = 16;
pub const MAX_PASSES: u32 = 4096;

/// The per-frame buffers of `tc` besides the octree.
pub struct TcTarget {
    pub frame: FrameTarget,
    pub params: Buffer,
    /// Per packet: where its traversal resumes (glsl/raycast/tc.comp).
    pub packet_state: Buffer,
    /// Per pass: packets still unfinished after it.
    pub unfinished: Buffer,
    pub packets: [u32; 2],
}

impl TcTarget {
    pub fn new(ctx: &Context, width: u32, height: u32, edge: u32) -> Result<Self> {
        let packets = [width.div_ceil(edge), height.div_ceil(edge)];
        Ok(TcTarget {
            frame: FrameTarget::new(ctx, width, height)?,
            params: ctx.storage_buffer("tc params", std::mem::size_of::<TcParams>() as u64)?,
            packet_state: ctx.storage_buffer(
                "tc packet state",
                packets[0] as u64 * packets[1] as u64 * 16,
            )?,
            unfinished: ctx
                .storage_buffer("tc unfinished packets per pass", MAX_PASSES as u64 * 4)?,
            packets,
        })
    }

    pub fn bytes(&self) -> u64 {
        self.frame.bytes() + self.params.size() + self.packet_state.size() + self.unfinished.size()
    }
}

/// Specialization constants (SpecId, value) of a raycast variant.
pub fn specialization(shape: SlabShape, slots: u32) -> [(u32, u32); 4] {
    [
        (0, shape.edge),
        (1, shape.slices),
        (2, slots),
        (3, shape.edge * shape.edge),
    ]
}

impl TcRenderer {
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_shape(ctx, SlabShape::default())
    }

    pub fn with_shape(ctx: &Context, shape: SlabShape) -> Result<Self> {
        if !(2..=16).contains(&shape.edge)
            || !(1..=16).contains(&shape.slices)
            || shape.edge * shape.edge > ctx.info().max_workgroup_invocations
        {
            return Err(Error::Invalid(format!(
                "slab {}x{}x{} is outside 2..16 rays per edge and 1..16 slices",
                shape.edge, shape.edge, shape.slices
            )));
        }
        Ok(TcRenderer {
            octree: OctreePipelines::new(ctx)?,
            raycast: ComputeStage::new(
                ctx,
                "raycast/tc",
                &specialization(shape, NODE_CACHE_SLOTS),
            )?,
            raycast_no_influence: ComputeStage::new(
                ctx,
                "raycast/tc",
                &specialization(shape, NODE_CACHE_SLOTS_NO_INFLUENCE),
            )?,
            shape,
        })
    }

    fn tc_params(&self, settings: &RenderSettings, switches: &TcSwitches) -> TcParams {
        let on = |b: bool| b as u32;
        let pixel =
            2.0 * (settings.camera.fov_y_deg.to_radians() * 0.5).tan() / settings.height as f64;
        TcParams {
            switches: [
                on(switches.node_cache),
                on(switches.influence_cache),
                on(switches.slab_cache),
                on(switches.lod),
            ],
            mode: [0, self.shape.edge, 0, 0],
            lod: [switches.lod_bias, 0.0, 0.0, pixel as f32],
        }
    }

    /// Records raycast passes `first..first + count` of a built tree into `cmd`.
    #[allow(clippy::too_many_arguments)]
    pub fn record_cast(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        switches: &TcSwitches,
        first: u32,
        count: u32,
    ) {
        let f = &target.frame;
        let stage = if switches.influence_cache {
            &self.raycast
        } else {
            &self.raycast_no_influence
        };
        let buffers = [
            &tree.params,
            &tree.nodes,
            &tree.neighbours,
            &tree.entry_values,
            &particles.pos_h,
            &particles.value,
            &particles.volume,
            &tree.lod_entry_values,
            &tree.lod_pos_h,
            &tree.lod_value,
            &tree.lod_volume,
            &tree.bounds,
            &f.params,
            &f.transfer,
            &f.image,
            &f.flags,
            &target.params,
            &tree.counters,
            &target.packet_state,
            &target.unfinished,
            &tree.lod_count,
        ];
        for pass in first..first + count {
            stage.dispatch(
                cmd,
                &buffers,
                bytemuck::bytes_of(&[pass, PASS_BUDGET]),
                [target.packets[0], target.packets[1], 1],
            );
            ctx.compute_barrier(cmd);
        }
    }

    /// One frame on allocated buffers: the octree build and the cast, timed.
    /// The cast runs in passes until every packet has finished (more
    /// submissions follow the first when the first's passes were not enough).
    #[allow(clippy::too_many_arguments)]
    pub fn render_frame(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
        timer: &mut GpuTimer,
    ) -> Result<Vec<(String, f64)>> {
        let tc = self.tc_params(settings, switches);
        ctx.submit_and_wait("tc frame", |cmd| {
            target.frame.record_update(ctx, cmd, settings)?;
            unsafe {
                ctx.device()
                    .cmd_update_buffer(cmd, target.params.raw(), 0, bytemuck::bytes_of(&tc))
            };
            ctx.cmd_fill(cmd, &target.unfinished, 0);
            ctx.compute_barrier(cmd);
            timer.begin(cmd);
            timer.mark(cmd, "start");
            self.octree.record(ctx, cmd, particles, tree, None);
            timer.mark(cmd, "build");
            self.record_cast(
                ctx,
                cmd,
                particles,
                tree,
                target,
                switches,
                0,
                PASSES_PER_SUBMIT,
            );
            timer.mark(cmd, "cast");
            Ok(())
        })?;
        let mut stages = timer.read()?;
        let mut passes = PASSES_PER_SUBMIT;
        loop {
            let left =
                ctx.read_pod::<u32>(&target.unfinished, passes as usize)?[passes as usize - 1];
            if left == 0 {
                break;
            }
            if passes >= MAX_PASSES {
                return Err(Error::Unsupported(format!(
                    "the tc raycast did not finish within {MAX_PASSES} passes ({left} packets left); use a larger step or a smaller image"
                )));
            }
            ctx.submit_and_wait("tc passes", |cmd| {
                timer.begin(cmd);
                timer.mark(cmd, "start");
                self.record_cast(
                    ctx,
                    cmd,
                    particles,
                    tree,
                    target,
                    switches,
                    passes,
                    PASSES_PER_SUBMIT,
                );
                timer.mark(cmd, "cast");
                Ok(())
            })?;
            for (name, ms) in timer.read()? {
                if let Some(entry) = stages.iter_mut().find(|(n, _)| *n == name) {
                    entry.1 += ms;
                }
            }
            passes += PASSES_PER_SUBMIT;
        }
        stages.push(("passes".into(), passes as f64));
        Ok(stages)
    }

    /// Renders once: upload, octree build (sizing its buffers), cast, readback.
    pub fn render(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
        switches: &TcSwitches,
    ) -> Result<(Image, RenderReport)> {
        settings.validate(set)?;
        let built = octree::build_for(ctx, &self.octree, set, field, octree::DEFAULT_MAX_DEPTH)?;
        let target = TcTarget::new(ctx, settings.width, settings.height, self.shape.edge)?;
        let mut timer = GpuTimer::new(ctx, 8)?;
        let mut stages = self.render_frame(
            ctx,
            &built.particles,
            &built.tree,
            &target,
            settings,
            switches,
            &mut timer,
        )?;
        stages.retain(|(n, _)| n != "passes");
        let image = target.frame.read_image(ctx)?;
        let flags = target.frame.read_flags(ctx)?;
        let mut report = RenderReport {
            timings_ms: stages,
            memory_bytes: built.particles.bytes() + built.tree.bytes() + target.bytes(),
            ..Default::default()
        };
        report.fallbacks = super::flag_fallbacks(&flags, settings);
        if image.has_non_finite() {
            return Err(Error::Unsupported(
                "the tc raycaster produced non-finite pixels; please report this input".into(),
            ));
        }
        Ok((image, report))
    }
}
