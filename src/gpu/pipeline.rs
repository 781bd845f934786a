//! One small abstraction for "a compute stage with these bindings and push
//! constants": pipelines built from the shader manifest, bound with push
//! descriptors, so recording never allocates descriptor sets.

use super::{Buffer, Context, Shared};
use crate::error::{Error, Result, VkResultExt};
use crate::gpu::shaders::{self, BindingKind, ShaderInfo};
use ash::vk;
use std::sync::Arc;

/// A compute pipeline for one manifest shader, with its push-descriptor set layout
/// and pipeline layout; destroyed on drop.
pub struct ComputeStage {
    /// The manifest entry the pipeline was built from (bindings, push-constant bytes).
    pub info: &'static ShaderInfo,
    /// Workgroup size and shared-memory bytes under this stage's specialization
    /// constants (reflected from the SPIR-V; the manifest holds the defaults).
    pub workgroup_size: [u32; 3],
    /// Bytes of `shared` memory a workgroup uses under this specialization (checked
    /// against the device's limit at creation).
    pub shared_bytes: u32,
    pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    shared: Arc<Shared>,
}

impl ComputeStage {
    /// Builds the pipeline of shader `name` (its path under `glsl/` without
    /// `.comp`), with specialization constants `(id, value)`.
    pub fn new(ctx: &Context, name: &str, specialization: &[(u32, u32)]) -> Result<Self> {
        Self::with_flags(ctx, name, specialization, vk::PipelineCreateFlags::empty())
    }

    /// As `new`, with pipeline creation flags (`CAPTURE_STATISTICS_KHR` for
    /// [`ComputeStage::executable_statistics`]).
    pub fn with_flags(
        ctx: &Context,
        name: &str,
        specialization: &[(u32, u32)],
        flags: vk::PipelineCreateFlags,
    ) -> Result<Self> {
        let info = shaders::find(name)
            .ok_or_else(|| Error::Unsupported(format!("no shader named {name} in the manifest")))?;
        // The manifest holds the default specialization's sizes; only a
        // specialized pipeline needs its SPIR-V reflected again.
        let (workgroup_size, shared_bytes) = if specialization.is_empty() {
            (info.workgroup_size, info.shared_bytes)
        } else {
            let r = info
                .reflect_with(specialization)
                .map_err(|e| Error::Unsupported(format!("shader {name}: {e}")))?;
            (r.workgroup_size, r.shared_bytes)
        };
        let limit = ctx.info().max_shared_memory_bytes;
        if shared_bytes > limit {
            return Err(Error::Unsupported(format!(
                "shader {name} with specialization {specialization:?} needs {} bytes of shared memory; {} allows {limit} per workgroup",
                shared_bytes,
                ctx.info().name
            )));
        }
        let device = &ctx.shared.device;
        let words = ash::util::read_spv(&mut std::io::Cursor::new(info.spirv))
            .map_err(|e| Error::Unsupported(format!("shader {name}: {e}")))?;
        let module = unsafe {
            device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .vk("vkCreateShaderModule")?;
        ctx.name_object(module, name);

        let bindings: Vec<vk::DescriptorSetLayoutBinding> = info
            .bindings
            .iter()
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b.binding)
                    .descriptor_count(1)
                    .descriptor_type(match b.kind {
                        BindingKind::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
                        BindingKind::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
                        BindingKind::SampledImage => vk::DescriptorType::SAMPLED_IMAGE,
                        BindingKind::UniformTexelBuffer => vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
                        _ => vk::DescriptorType::STORAGE_BUFFER,
                    })
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let result = (|| {
            let set_layout = unsafe {
                device.create_descriptor_set_layout(
                    &vk::DescriptorSetLayoutCreateInfo::default()
                        .flags(vk::DescriptorSetLayoutCreateFlags::PUSH_DESCRIPTOR_KHR)
                        .bindings(&bindings),
                    None,
                )
            }
            .vk("vkCreateDescriptorSetLayout")?;
            ctx.name_object(set_layout, &format!("{name} set layout"));
            let ranges = [vk::PushConstantRange::default()
                .stage_flags(vk::ShaderStageFlags::COMPUTE)
                .offset(0)
                .size(info.push_constant_bytes)];
            let set_layouts = [set_layout];
            let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
            if info.push_constant_bytes > 0 {
                layout_info = layout_info.push_constant_ranges(&ranges);
            }
            let layout = match unsafe { device.create_pipeline_layout(&layout_info, None) } {
                Ok(l) => l,
                Err(e) => {
                    unsafe { device.destroy_descriptor_set_layout(set_layout, None) };
                    return Err(Error::vk("vkCreatePipelineLayout", e));
                }
            };
            ctx.name_object(layout, &format!("{name} layout"));

            let entries: Vec<vk::SpecializationMapEntry> = specialization
                .iter()
                .enumerate()
                .map(|(i, (id, _))| {
                    vk::SpecializationMapEntry::default()
                        .constant_id(*id)
                        .offset(4 * i as u32)
                        .size(4)
                })
                .collect();
            let data: Vec<u8> = specialization
                .iter()
                .flat_map(|(_, v)| v.to_ne_bytes())
                .collect();
            let spec = vk::SpecializationInfo::default()
                .map_entries(&entries)
                .data(&data);
            let mut stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(c"main");
            // Full subgroups keep scan_rank() a permutation; only possible where the
            // workgroup's x size is a multiple of the largest subgroup size.
            if ctx.info().full_subgroups
                && workgroup_size[0] % ctx.info().max_subgroup_size.max(1) == 0
            {
                stage = stage.flags(vk::PipelineShaderStageCreateFlags::REQUIRE_FULL_SUBGROUPS_EXT);
            }
            if !specialization.is_empty() {
                stage = stage.specialization_info(&spec);
            }
            let pipeline_info = vk::ComputePipelineCreateInfo::default()
                .flags(flags)
                .stage(stage)
                .layout(layout);
            let pipeline = match unsafe {
                device.create_compute_pipelines(ctx.shared.pipeline_cache, &[pipeline_info], None)
            } {
                Ok(p) => p[0],
                Err((_, e)) => {
                    unsafe {
                        device.destroy_pipeline_layout(layout, None);
                        device.destroy_descriptor_set_layout(set_layout, None);
                    }
                    return Err(Error::vk("vkCreateComputePipelines", e));
                }
            };
            ctx.name_object(pipeline, name);
            ctx.shared
                .pipelines_created
                .store(true, std::sync::atomic::Ordering::Relaxed);
            Ok((pipeline, layout, set_layout))
        })();
        unsafe { device.destroy_shader_module(module, None) };
        let (pipeline, layout, set_layout) = result?;
        Ok(ComputeStage {
            info,
            workgroup_size,
            shared_bytes,
            pipeline,
            layout,
            set_layout,
            shared: ctx.shared.clone(),
        })
    }

    /// The driver's statistics of this pipeline's executables (name, value), via
    /// VK_KHR_pipeline_executable_properties. The pipeline must have been built
    /// with `CAPTURE_STATISTICS_KHR` on a device with `pipeline_statistics`.
    pub fn executable_statistics(&self, ctx: &Context) -> Result<Vec<(String, f64)>> {
        if !ctx.info().pipeline_statistics {
            return Err(Error::Unsupported(
                "this device does not report pipeline statistics".into(),
            ));
        }
        let ext = ash::khr::pipeline_executable_properties::Device::new(
            &ctx.shared.instance,
            &ctx.shared.device,
        );
        let executables = unsafe {
            ext.get_pipeline_executable_properties(
                &vk::PipelineInfoKHR::default().pipeline(self.pipeline),
            )
        }
        .vk("vkGetPipelineExecutablePropertiesKHR")?;
        let mut out = Vec::new();
        for index in 0..executables.len() as u32 {
            let stats = unsafe {
                ext.get_pipeline_executable_statistics(
                    &vk::PipelineExecutableInfoKHR::default()
                        .pipeline(self.pipeline)
                        .executable_index(index),
                )
            }
            .vk("vkGetPipelineExecutableStatisticsKHR")?;
            for st in stats {
                let name = st
                    .name_as_c_str()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                // SAFETY: `format` says which member of the union the driver wrote.
                let value = unsafe {
                    match st.format {
                        vk::PipelineExecutableStatisticFormatKHR::BOOL32 => st.value.b32 as f64,
                        vk::PipelineExecutableStatisticFormatKHR::INT64 => st.value.i64 as f64,
                        vk::PipelineExecutableStatisticFormatKHR::UINT64 => st.value.u64 as f64,
                        vk::PipelineExecutableStatisticFormatKHR::FLOAT64 => st.value.f64,
                        _ => f64::NAN,
                    }
                };
                out.push((name, value));
            }
        }
        Ok(out)
    }

    /// Binds the pipeline, pushes `buffers[i]` as binding i
    /// and the push constants, and dispatches `groups` workgroups. Overwrites
    /// the compute pipeline, descriptor set 0 and push-constant state.
    pub fn dispatch(
        &self,
        cmd: vk::CommandBuffer,
        buffers: &[&Buffer],
        push: &[u8],
        groups: [u32; 3],
    ) {
        self.bind(cmd, buffers, push);
        if groups.iter().all(|g| *g > 0) {
            unsafe {
                self.shared
                    .device
                    .cmd_dispatch(cmd, groups[0], groups[1], groups[2])
            };
        }
    }

    /// As [`dispatch`](Self::dispatch), with the group counts read from
    /// `args` (a `VkDispatchIndirectCommand` at `offset`).
    pub fn dispatch_indirect(
        &self,
        cmd: vk::CommandBuffer,
        buffers: &[&Buffer],
        push: &[u8],
        args: &Buffer,
        offset: u64,
    ) {
        self.bind(cmd, buffers, push);
        unsafe {
            self.shared
                .device
                .cmd_dispatch_indirect(cmd, args.raw, offset)
        };
    }

    /// As [`dispatch`](Self::dispatch) for a shader with one storage image:
    /// `image` (in `GENERAL` layout) is bound at the shader's storage-image
    /// binding, `buffers[i]` at every other binding i.
    pub fn dispatch_with_image(
        &self,
        cmd: vk::CommandBuffer,
        buffers: &[&Buffer],
        image: vk::ImageView,
        push: &[u8],
        groups: [u32; 3],
    ) {
        self.bind_with(cmd, buffers, Some(image), None, push);
        if groups.iter().all(|g| *g > 0) {
            unsafe {
                self.shared
                    .device
                    .cmd_dispatch(cmd, groups[0], groups[1], groups[2])
            };
        }
    }

    /// As [`dispatch`](Self::dispatch) for a shader with one sampled image
    /// (`texture2D`, read with `texelFetch`): `image` is bound at the shader's
    /// sampled-image binding in `layout`, `buffers[i]` at every other binding i.
    pub fn dispatch_with_sampled_image(
        &self,
        cmd: vk::CommandBuffer,
        buffers: &[&Buffer],
        image: vk::ImageView,
        layout: vk::ImageLayout,
        push: &[u8],
        groups: [u32; 3],
    ) {
        self.bind_with(cmd, buffers, None, Some((image, layout)), push);
        if groups.iter().all(|g| *g > 0) {
            unsafe {
                self.shared
                    .device
                    .cmd_dispatch(cmd, groups[0], groups[1], groups[2])
            };
        }
    }

    fn bind(&self, cmd: vk::CommandBuffer, buffers: &[&Buffer], push: &[u8]) {
        self.bind_with(cmd, buffers, None, None, push)
    }

    fn bind_with(
        &self,
        cmd: vk::CommandBuffer,
        buffers: &[&Buffer],
        image: Option<vk::ImageView>,
        sampled: Option<(vk::ImageView, vk::ImageLayout)>,
        push: &[u8],
    ) {
        let is_image = |b: &&shaders::BindingInfo| {
            matches!(
                b.kind,
                BindingKind::StorageImage | BindingKind::SampledImage
            )
        };
        let is_texel =
            |b: &&shaders::BindingInfo| matches!(b.kind, BindingKind::UniformTexelBuffer);
        let image_info = [vk::DescriptorImageInfo::default()
            .image_view(image.unwrap_or_default())
            .image_layout(vk::ImageLayout::GENERAL)];
        // buffers[i] is binding i; bindings the compiler removed as unused are skipped.
        let buffer_of = |binding: &shaders::BindingInfo| {
            *buffers.get(binding.binding as usize).unwrap_or_else(|| {
                panic!(
                    "{}: no buffer given for binding {} ({})",
                    self.info.name, binding.binding, binding.name
                )
            })
        };
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = self
            .info
            .bindings
            .iter()
            .filter(|b| !is_image(b) && !is_texel(b))
            .map(|binding| {
                [vk::DescriptorBufferInfo::default()
                    .buffer(buffer_of(binding).raw)
                    .offset(0)
                    .range(vk::WHOLE_SIZE)]
            })
            .collect();
        // Texel views: a buffer without a texel format bound here is a
        // mistake in topocast's own code, not something input can cause.
        let views: Vec<[vk::BufferView; 1]> = self
            .info
            .bindings
            .iter()
            .filter(is_texel)
            .map(|binding| {
                let buffer = buffer_of(binding);
                [buffer.texel_view().unwrap_or_else(|| {
                    panic!(
                        "{}: binding {} ({}) reads buffer '{}' as texels, which has no texel format",
                        self.info.name,
                        binding.binding,
                        binding.name,
                        buffer.name()
                    )
                })]
            })
            .collect();
        let mut writes: Vec<vk::WriteDescriptorSet> = self
            .info
            .bindings
            .iter()
            .filter(|b| !is_image(b) && !is_texel(b))
            .zip(infos.iter())
            .map(|(binding, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_binding(binding.binding)
                    .descriptor_type(match binding.kind {
                        BindingKind::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
                        _ => vk::DescriptorType::STORAGE_BUFFER,
                    })
                    .buffer_info(info)
            })
            .collect();
        for (binding, view) in self.info.bindings.iter().filter(is_texel).zip(views.iter()) {
            writes.push(
                vk::WriteDescriptorSet::default()
                    .dst_binding(binding.binding)
                    .descriptor_type(vk::DescriptorType::UNIFORM_TEXEL_BUFFER)
                    .texel_buffer_view(view),
            );
        }
        let sampled_info = [vk::DescriptorImageInfo::default()
            .image_view(sampled.map(|s| s.0).unwrap_or_default())
            .image_layout(sampled.map(|s| s.1).unwrap_or(vk::ImageLayout::GENERAL))];
        for binding in self.info.bindings.iter().filter(|b| is_image(b)) {
            let storage = matches!(binding.kind, BindingKind::StorageImage);
            assert!(
                if storage {
                    image.is_some()
                } else {
                    sampled.is_some()
                },
                "{}: binding {} is a {} image; use dispatch_with_{}image",
                self.info.name,
                binding.binding,
                if storage { "storage" } else { "sampled" },
                if storage { "" } else { "sampled_" }
            );
            writes.push(
                vk::WriteDescriptorSet::default()
                    .dst_binding(binding.binding)
                    .descriptor_type(if storage {
                        vk::DescriptorType::STORAGE_IMAGE
                    } else {
                        vk::DescriptorType::SAMPLED_IMAGE
                    })
                    .image_info(if storage { &image_info } else { &sampled_info }),
            );
        }
        let device = &self.shared.device;
        unsafe {
            device.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline);
            self.shared.push_descriptor.cmd_push_descriptor_set(
                cmd,
                vk::PipelineBindPoint::COMPUTE,
                self.layout,
                0,
                &writes,
            );
            if !push.is_empty() {
                let mut bytes = push.to_vec();
                bytes.resize(self.info.push_constant_bytes as usize, 0);
                device.cmd_push_constants(
                    cmd,
                    self.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    &bytes,
                );
            }
        }
    }

    /// Workgroups needed to cover `n` invocations along x.
    pub fn groups_for(&self, n: u32) -> u32 {
        n.div_ceil(self.info.workgroup_size[0].max(1))
    }
}

impl Drop for ComputeStage {
    fn drop(&mut self) {
        unsafe {
            let device = &self.shared.device;
            device.destroy_pipeline(self.pipeline, None);
            device.destroy_pipeline_layout(self.layout, None);
            device.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
