//! A minimal host Vulkan "engine" for `examples/embed.rs` (and
//! `tests/embed.rs`): it creates its own instance, device and queue with what
//! topocast needs, its own particle buffers (host-visible memory it
//! allocates and maps itself) and its own storage image, records topocast into
//! its own command buffer, and reads the image back.
#![allow(dead_code)]

use ash::vk;
use std::ffi::CStr;
use std::sync::Mutex;

/// Validation messages the host's debug messenger saw.
pub static MESSAGES: Mutex<Vec<String>> = Mutex::new(Vec::new());

unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut std::ffi::c_void,
) -> vk::Bool32 {
    if !data.is_null()
        && severity.intersects(
            vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
        )
    {
        let text = unsafe { (*data).message_as_c_str() }
            .map(|m| m.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Ok(mut m) = MESSAGES.lock() {
            m.push(text);
        }
    }
    vk::FALSE
}

pub struct Host {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub validation: bool,
    messenger: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    memory_properties: vk::PhysicalDeviceMemoryProperties,
}

/// A buffer or image with the memory the host allocated for it.
pub struct HostBuffer {
    pub buffer: vk::Buffer,
    pub memory: vk::DeviceMemory,
    pub size: u64,
}

pub struct HostImage {
    pub image: vk::Image,
    pub view: vk::ImageView,
    pub memory: vk::DeviceMemory,
    pub width: u32,
    pub height: u32,
}

impl Host {
    /// Instance (with the validation layer and debug utils when installed),
    /// the first adapter with a compute queue (a discrete GPU first), and a
    /// device with what topocast requires: Vulkan 1.2, `VK_KHR_push_descriptor`,
    /// subgroup operations (basic, vote, arithmetic, ballot, shuffle), and
    /// where offered the subgroup-size-control features.
    pub fn new() -> Result<Host, String> {
        let entry = unsafe { ash::Entry::load() }.map_err(|e| format!("no Vulkan loader: {e}"))?;
        let layers = unsafe { entry.enumerate_instance_layer_properties() }.unwrap_or_default();
        let want_validation = std::env::var("TOPOCAST_VALIDATION")
            .map(|v| v != "0" && v != "off")
            .unwrap_or(true);
        let validation_name = c"VK_LAYER_KHRONOS_validation";
        let validation = want_validation
            && layers.iter().any(|l| {
                l.layer_name_as_c_str()
                    .map(|n| n == validation_name)
                    .unwrap_or(false)
            });
        let app = vk::ApplicationInfo::default()
            .application_name(c"topocast embed example")
            .api_version(vk::API_VERSION_1_3);
        let layer_ptrs = if validation {
            vec![validation_name.as_ptr()]
        } else {
            vec![]
        };
        let ext_ptrs = if validation {
            vec![
                ash::ext::debug_utils::NAME.as_ptr(),
                ash::ext::validation_features::NAME.as_ptr(),
            ]
        } else {
            vec![]
        };
        // Synchronization validation too: the host checks topocast's barriers.
        let sync = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&sync);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layer_ptrs)
            .enabled_extension_names(&ext_ptrs);
        if validation {
            info = info.push_next(&mut features);
        }
        let instance = unsafe { entry.create_instance(&info, None) }
            .map_err(|e| format!("vkCreateInstance: {e}"))?;
        let messenger = if validation {
            let utils = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                        | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(on_message));
            let m = unsafe { utils.create_debug_utils_messenger(&info, None) }
                .map_err(|e| format!("vkCreateDebugUtilsMessengerEXT: {e}"))?;
            Some((utils, m))
        } else {
            None
        };
        let devices =
            unsafe { instance.enumerate_physical_devices() }.map_err(|e| format!("{e}"))?;
        let mut best: Option<(u32, vk::PhysicalDevice, u32)> = None;
        for pd in devices {
            let props = unsafe { instance.get_physical_device_properties(pd) };
            let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
            let Some(family) = families
                .iter()
                .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            else {
                continue;
            };
            let rank = match props.device_type {
                vk::PhysicalDeviceType::DISCRETE_GPU => 0,
                vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
                vk::PhysicalDeviceType::CPU => 3,
                _ => 2,
            };
            if best.map(|b| rank < b.0).unwrap_or(true) {
                best = Some((rank, pd, family as u32));
            }
        }
        let (_, physical_device, queue_family) = best.ok_or("no adapter with a compute queue")?;
        let props = unsafe { instance.get_physical_device_properties(physical_device) };
        // Subgroup size control (core in 1.3): topocast asks for full subgroups where offered.
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut v13);
        unsafe { instance.get_physical_device_features2(physical_device, &mut f2) };
        let (size_control, full) = (
            v13.subgroup_size_control == vk::TRUE,
            v13.compute_full_subgroups == vk::TRUE,
        );
        let mut enable13 = vk::PhysicalDeviceVulkan13Features::default()
            .subgroup_size_control(size_control)
            .compute_full_subgroups(full);
        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let exts = [ash::khr::push_descriptor::NAME.as_ptr()];
        let mut info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&exts);
        if props.api_version >= vk::API_VERSION_1_3 {
            info = info.push_next(&mut enable13);
        }
        let device = unsafe { instance.create_device(physical_device, &info, None) }
            .map_err(|e| format!("vkCreateDevice: {e}"))?;
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let memory_properties =
            unsafe { instance.get_physical_device_memory_properties(physical_device) };
        Ok(Host {
            entry,
            instance,
            physical_device,
            device,
            queue,
            queue_family,
            validation,
            messenger,
            memory_properties,
        })
    }

    pub fn device_name(&self) -> String {
        let props = unsafe {
            self.instance
                .get_physical_device_properties(self.physical_device)
        };
        props
            .device_name_as_c_str()
            .map(|n: &CStr| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    fn memory_type(&self, bits: u32, flags: vk::MemoryPropertyFlags) -> Result<u32, String> {
        (0..self.memory_properties.memory_type_count)
            .find(|&i| {
                bits & (1 << i) != 0
                    && self.memory_properties.memory_types[i as usize]
                        .property_flags
                        .contains(flags)
            })
            .ok_or_else(|| format!("no memory type with {flags:?}"))
    }

    /// A buffer in host-visible, coherent memory, filled with `data` (or zeros).
    pub fn buffer(
        &self,
        size: u64,
        usage: vk::BufferUsageFlags,
        data: Option<&[u8]>,
    ) -> Result<HostBuffer, String> {
        let d = &self.device;
        let buffer = unsafe {
            d.create_buffer(
                &vk::BufferCreateInfo::default().size(size).usage(usage),
                None,
            )
        }
        .map_err(|e| format!("vkCreateBuffer: {e}"))?;
        let req = unsafe { d.get_buffer_memory_requirements(buffer) };
        let kind = self.memory_type(
            req.memory_type_bits,
            vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT,
        )?;
        let memory = unsafe {
            d.allocate_memory(
                &vk::MemoryAllocateInfo::default()
                    .allocation_size(req.size)
                    .memory_type_index(kind),
                None,
            )
        }
        .map_err(|e| format!("vkAllocateMemory: {e}"))?;
        unsafe { d.bind_buffer_memory(buffer, memory, 0) }
            .map_err(|e| format!("vkBindBufferMemory: {e}"))?;
        if let Some(bytes) = data {
            let ptr = unsafe { d.map_memory(memory, 0, size, vk::MemoryMapFlags::empty()) }
                .map_err(|e| format!("vkMapMemory: {e}"))? as *mut u8;
            unsafe {
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), ptr, bytes.len());
                d.unmap_memory(memory);
            }
        }
        Ok(HostBuffer {
            buffer,
            memory,
            size,
        })
    }

    pub fn read(&self, b: &HostBuffer) -> Result<Vec<u8>, String> {
        let d = &self.device;
        let ptr = unsafe { d.map_memory(b.memory, 0, b.size, vk::MemoryMapFlags::empty()) }
            .map_err(|e| format!("vkMapMemory: {e}"))? as *const u8;
        let out = unsafe { std::slice::from_raw_parts(ptr, b.size as usize) }.to_vec();
        unsafe { d.unmap_memory(b.memory) };
        Ok(out)
    }

    /// A device-local `R8G8B8A8_UNORM` image usable as a storage image and a copy source.
    pub fn storage_image(&self, width: u32, height: u32) -> Result<HostImage, String> {
        let d = &self.device;
        let image = unsafe {
            d.create_image(
                &vk::ImageCreateInfo::default()
                    .image_type(vk::ImageType::TYPE_2D)
                    .format(vk::Format::R8G8B8A8_UNORM)
                    .extent(vk::Extent3D {
                        width,
                        height,
                        depth: 1,
                    })
                    .mip_levels(1)
                    .array_layers(1)
                    .samples(vk::SampleCountFlags::TYPE_1)
                    .tiling(vk::ImageTiling::OPTIMAL)
                    .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC),
                None,
            )
        }
        .map_err(|e| format!("vkCreateImage: {e}"))?;
        let req = unsafe { d.get_image_memory_requirements(image) };
        let kind = self.memory_type(req.memory_type_bits, vk::MemoryPropertyFlags::DEVICE_LOCAL)?;
        let memory = unsafe {
            d.allocate_memory(
                &vk::MemoryAllocateInfo::default()
                    .allocation_size(req.size)
                    .memory_type_index(kind),
                None,
            )
        }
        .map_err(|e| format!("vkAllocateMemory: {e}"))?;
        unsafe { d.bind_image_memory(image, memory, 0) }
            .map_err(|e| format!("vkBindImageMemory: {e}"))?;
        let view = unsafe {
            d.create_image_view(
                &vk::ImageViewCreateInfo::default()
                    .image(image)
                    .view_type(vk::ImageViewType::TYPE_2D)
                    .format(vk::Format::R8G8B8A8_UNORM)
                    .subresource_range(color_range()),
                None,
            )
        }
        .map_err(|e| format!("vkCreateImageView: {e}"))?;
        Ok(HostImage {
            image,
            view,
            memory,
            width,
            height,
        })
    }

    pub fn free_buffer(&self, b: HostBuffer) {
        unsafe {
            self.device.destroy_buffer(b.buffer, None);
            self.device.free_memory(b.memory, None);
        }
    }

    pub fn free_image(&self, i: HostImage) {
        unsafe {
            self.device.destroy_image_view(i.view, None);
            self.device.destroy_image(i.image, None);
            self.device.free_memory(i.memory, None);
        }
    }

    /// Records `body` into a fresh command buffer, submits it and waits.
    pub fn submit(
        &self,
        body: impl FnOnce(vk::CommandBuffer) -> Result<(), String>,
    ) -> Result<(), String> {
        let d = &self.device;
        let pool = unsafe {
            d.create_command_pool(
                &vk::CommandPoolCreateInfo::default().queue_family_index(self.queue_family),
                None,
            )
        }
        .map_err(|e| format!("vkCreateCommandPool: {e}"))?;
        let result = (|| {
            let cmd = unsafe {
                d.allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default()
                        .command_pool(pool)
                        .level(vk::CommandBufferLevel::PRIMARY)
                        .command_buffer_count(1),
                )
            }
            .map_err(|e| format!("vkAllocateCommandBuffers: {e}"))?[0];
            unsafe {
                d.begin_command_buffer(
                    cmd,
                    &vk::CommandBufferBeginInfo::default()
                        .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
                )
            }
            .map_err(|e| format!("vkBeginCommandBuffer: {e}"))?;
            body(cmd)?;
            unsafe { d.end_command_buffer(cmd) }.map_err(|e| format!("vkEndCommandBuffer: {e}"))?;
            let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None) }
                .map_err(|e| format!("{e}"))?;
            let cmds = [cmd];
            let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
            let r = unsafe { d.queue_submit(self.queue, &submit, fence) }
                .and_then(|_| unsafe { d.wait_for_fences(&[fence], true, u64::MAX) })
                .map_err(|e| format!("submit: {e}"));
            unsafe { d.destroy_fence(fence, None) };
            r
        })();
        unsafe { d.destroy_command_pool(pool, None) };
        result
    }
}

pub fn color_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1)
}

impl Drop for Host {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            if let Some((utils, m)) = self.messenger.take() {
                utils.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// What one run of the example produced.
pub struct Report {
    pub device: String,
    pub particles: usize,
    /// Largest difference of any 8-bit channel from topocast's own render
    /// (the `topocast render` path: `TcRenderer::render`) of the same particles and camera.
    pub max_difference: u8,
    pub attempts: u32,
    pub topocast_bytes: u64,
}

/// The host's own particles: a ball of `n` jittered points, support `h`,
/// a smooth field (a deterministic generator of its own).
pub fn host_particles(n: usize) -> (Vec<[f32; 4]>, Vec<f32>) {
    let mut state = 0x2545f4914f6cdd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let (mut pos_h, mut value) = (Vec::with_capacity(n), Vec::with_capacity(n));
    while pos_h.len() < n {
        let p = [2.0 * next() - 1.0, 2.0 * next() - 1.0, 2.0 * next() - 1.0];
        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 1.0 {
            pos_h.push([p[0], p[1], p[2], 0.18]);
            value.push(p[1] + 0.3 * (6.0 * p[0]).sin());
        }
    }
    (pos_h, value)
}

/// The whole host: its device, buffers and image; topocast recorded into its
/// command buffer; the image read back (and written to `out` as PNG), and
/// compared with topocast's own render of the same particles and camera.
pub fn run(
    width: u32,
    height: u32,
    particles: usize,
    out: Option<&std::path::Path>,
) -> Result<Report, String> {
    use topocast::embed::{EmbeddedTc, HostParticles};
    use topocast::render::tc::{TcRenderer, TcSwitches};
    use topocast::render::{Edge, RenderSettings};
    use topocast::{ParticleSet, TransferFunction};

    let host = Host::new()?;
    let (pos_h, value) = host_particles(particles);
    let n = pos_h.len();
    // topocast reads the particles as storage and as uniform texel buffers.
    let particle_usage =
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER;
    let pos_buf = host.buffer(
        (n * 16) as u64,
        particle_usage,
        Some(bytemuck::cast_slice(&pos_h)),
    )?;
    let val_buf = host.buffer(
        (n * 4) as u64,
        particle_usage,
        Some(bytemuck::cast_slice(&value)),
    )?;
    let image = host.storage_image(width, height)?;
    let readback = host.buffer(
        width as u64 * height as u64 * 4,
        vk::BufferUsageFlags::TRANSFER_DST,
        None,
    )?;
    let report = (|| -> Result<Report, String> {
        let ctx = topocast::Context::from_raw(topocast::gpu::RawHandles {
            instance: host.instance.clone(),
            physical_device: host.physical_device,
            device: host.device.clone(),
            queue: host.queue,
            queue_family: host.queue_family,
            debug_utils: host.validation,
        })
        .map_err(|e| e.to_string())?;
        // The same view and colours `topocast render --input FILE` picks for these particles.
        let set = ParticleSet {
            positions: pos_h.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            support: pos_h.iter().map(|p| p[3]).collect(),
            fields: vec![("value".into(), value.clone())],
        };
        let transfer = TransferFunction::preset("coolwarm", ParticleSet::field_range(&value))
            .map_err(|e| e.to_string())?;
        let settings =
            RenderSettings::for_particles(&set, set.three_quarter_view(), transfer, width, height)
                .with_edge(Edge::Soft, &set);
        let mut renderer = EmbeddedTc::new(
            &ctx,
            &HostParticles {
                pos_h: pos_buf.buffer,
                value: val_buf.buffer,
                count: n as u32,
            },
            width,
            height,
        )
        .map_err(|e| e.to_string())?;
        let switches = TcSwitches::default();
        let d = &host.device;
        let mut attempts = 0;
        loop {
            attempts += 1;
            host.submit(|cmd| unsafe {
                // The host's writes (mapped memory) before topocast's reads; its image ready for writes.
                let host_to_shader = [vk::MemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::HOST_WRITE)
                    .dst_access_mask(vk::AccessFlags::SHADER_READ)];
                let to_general = [vk::ImageMemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::empty())
                    .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
                    .old_layout(vk::ImageLayout::UNDEFINED)
                    .new_layout(vk::ImageLayout::GENERAL)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .image(image.image)
                    .subresource_range(color_range())];
                d.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::HOST | vk::PipelineStageFlags::TOP_OF_PIPE,
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::DependencyFlags::empty(),
                    &host_to_shader,
                    &[],
                    &to_general,
                );
                renderer
                    .record(&ctx, cmd, &settings, &switches, image.view)
                    .map_err(|e| e.to_string())?;
                // topocast's image writes before the host's copy.
                let to_copy = [vk::ImageMemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                    .dst_access_mask(vk::AccessFlags::TRANSFER_READ)
                    .old_layout(vk::ImageLayout::GENERAL)
                    .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .image(image.image)
                    .subresource_range(color_range())];
                d.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::DependencyFlags::empty(),
                    &[],
                    &[],
                    &to_copy,
                );
                let region = [vk::BufferImageCopy::default()
                    .image_subresource(
                        vk::ImageSubresourceLayers::default()
                            .aspect_mask(vk::ImageAspectFlags::COLOR)
                            .layer_count(1),
                    )
                    .image_extent(vk::Extent3D {
                        width,
                        height,
                        depth: 1,
                    })];
                d.cmd_copy_image_to_buffer(
                    cmd,
                    image.image,
                    vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                    readback.buffer,
                    &region,
                );
                let to_host = [vk::MemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                    .dst_access_mask(vk::AccessFlags::HOST_READ)];
                d.cmd_pipeline_barrier(
                    cmd,
                    vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::HOST,
                    vk::DependencyFlags::empty(),
                    &to_host,
                    &[],
                    &[],
                );
                Ok(())
            })?;
            if renderer.frame_complete(&ctx).map_err(|e| e.to_string())? {
                break;
            }
            if attempts >= 4 {
                return Err("the frame did not complete in 4 recordings".into());
            }
        }
        let pixels = host.read(&readback)?;
        let embedded = image::RgbaImage::from_raw(width, height, pixels).ok_or("image size")?;
        if let Some(path) = out {
            embedded
                .save(path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            // The same particles for `topocast render --input`.
            std::fs::write(path.with_extension("csv"), set.to_csv()).map_err(|e| e.to_string())?;
        }
        let (own, _) = TcRenderer::new(&ctx)
            .and_then(|tc| tc.render(&ctx, &set, &value, &settings, &switches))
            .map_err(|e| e.to_string())?;
        let own = own.to_rgba8();
        let max_difference = embedded
            .as_raw()
            .iter()
            .zip(own.as_raw())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap_or(0);
        Ok(Report {
            device: host.device_name(),
            particles: n,
            max_difference,
            attempts,
            topocast_bytes: renderer.bytes(),
        })
    })();
    host.free_buffer(pos_buf);
    host.free_buffer(val_buf);
    host.free_buffer(readback);
    host.free_image(image);
    report
}
