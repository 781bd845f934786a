//! A minimal host Vulkan "engine" for `examples/embed/` (and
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
        // A host that checks topocast's barriers must not pass silently
        // without the layer (as the test suite, tests/common).
        if want_validation
            && !validation
            && std::env::var_os("TOPOCAST_ALLOW_NO_VALIDATION").is_none()
        {
            return Err("the validation layer (vulkan-validationlayers) is not installed; \
                        set TOPOCAST_VALIDATION=off or TOPOCAST_ALLOW_NO_VALIDATION=1 to run without it"
                .into());
        }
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
                // Graphics too: the host draws its mesh on the same queue.
                .position(|f| {
                    f.queue_flags
                        .contains(vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS)
                })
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
        let (_, physical_device, queue_family) =
            best.ok_or("no adapter with a graphics and compute queue")?;
        let props = unsafe { instance.get_physical_device_properties(physical_device) };
        // Subgroup size control (core in 1.3): topocast asks for full subgroups where offered.
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut v13);
        unsafe { instance.get_physical_device_features2(physical_device, &mut f2) };
        let (size_control, full) = (
            v13.subgroup_size_control == vk::TRUE,
            v13.compute_full_subgroups == vk::TRUE,
        );
        // Dynamic rendering: the host's own mesh pass (no render pass objects).
        let mut enable13 = vk::PhysicalDeviceVulkan13Features::default()
            .subgroup_size_control(size_control)
            .compute_full_subgroups(full)
            .dynamic_rendering(true);
        if v13.dynamic_rendering != vk::TRUE {
            return Err("the host's mesh pass needs dynamic rendering (Vulkan 1.3)".into());
        }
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
        self.image(
            width,
            height,
            vk::Format::R8G8B8A8_UNORM,
            vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
        )
    }

    /// A device-local 2D image of `format` and `usage` with a view of its
    /// colour (or, for a depth format, depth) aspect.
    pub fn image(
        &self,
        width: u32,
        height: u32,
        format: vk::Format,
        usage: vk::ImageUsageFlags,
    ) -> Result<HostImage, String> {
        let range = if format == DEPTH_FORMAT {
            depth_range()
        } else {
            color_range()
        };
        let d = &self.device;
        let image = unsafe {
            d.create_image(
                &vk::ImageCreateInfo::default()
                    .image_type(vk::ImageType::TYPE_2D)
                    .format(format)
                    .extent(vk::Extent3D {
                        width,
                        height,
                        depth: 1,
                    })
                    .mip_levels(1)
                    .array_layers(1)
                    .samples(vk::SampleCountFlags::TYPE_1)
                    .tiling(vk::ImageTiling::OPTIMAL)
                    .usage(usage),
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
                    .format(format)
                    .subresource_range(range),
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

    /// Records the copy of `image` (its colour aspect, in
    /// `TRANSFER_SRC_OPTIMAL`) into `buffer`, and makes it visible to the
    /// host's reads.
    pub fn record_copy_to_host(
        &self,
        cmd: vk::CommandBuffer,
        image: &HostImage,
        buffer: &HostBuffer,
    ) {
        let region = [vk::BufferImageCopy::default()
            .image_subresource(
                vk::ImageSubresourceLayers::default()
                    .aspect_mask(vk::ImageAspectFlags::COLOR)
                    .layer_count(1),
            )
            .image_extent(vk::Extent3D {
                width: image.width,
                height: image.height,
                depth: 1,
            })];
        let to_host = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ)];
        unsafe {
            self.device.cmd_copy_image_to_buffer(
                cmd,
                image.image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer.buffer,
                &region,
            );
            self.device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &to_host,
                &[],
                &[],
            );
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

/// The host's depth buffer format (sampled by topocast's depth pass).
pub const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;

pub fn depth_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::DEPTH)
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
    let (pos_buf, val_buf) = upload_particles(&host, &pos_h, &value)?;
    let image = host.storage_image(width, height)?;
    let readback = host.buffer(
        width as u64 * height as u64 * 4,
        vk::BufferUsageFlags::TRANSFER_DST,
        None,
    )?;
    let report = (|| -> Result<Report, String> {
        let ctx = context(&host)?;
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
                host.record_copy_to_host(cmd, &image, &readback);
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

// ---------------------------------------------------------------------------
// Depth-aware compositing: the host draws an opaque mesh with its own
// graphics pipeline and depth buffer, topocast ends its rays at that depth
// and writes premultiplied linear RGBA (rgba16f), and the host blends the
// volume over its mesh (ONE, ONE_MINUS_SRC_ALPHA; done on the CPU here).

/// The host's projection x view for topocast's `camera` (Vulkan clip space:
/// y down, depth 0..1), the matrix it rasterises its mesh with.
pub fn view_projection(camera: &topocast::Camera, width: u32, height: u32) -> glam::Mat4 {
    let v = |a: [f64; 3]| glam::Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
    let view = glam::Mat4::look_at_rh(v(camera.position), v(camera.target), v(camera.up));
    let mut projection = glam::Mat4::perspective_rh(
        (camera.fov_y_deg as f32).to_radians(),
        width as f32 / height as f32,
        0.05,
        100.0,
    );
    projection.y_axis.y = -projection.y_axis.y;
    projection * view
}

/// IEEE half to single precision (the host reads back its rgba16f image).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let mant = (h & 0x3ff) as f32;
    sign * match exp {
        0 => mant * 2f32.powi(-24),
        31 if mant == 0.0 => f32::INFINITY,
        31 => f32::NAN,
        e => (1.0 + mant / 1024.0) * 2f32.powi(e - 15),
    }
}

/// The host's graphics pipeline for its opaque mesh: position and colour per
/// vertex, depth-tested and written, dynamic rendering into
/// `R32G32B32A32_SFLOAT` colour and [`DEPTH_FORMAT`] depth.
pub struct MeshPipeline {
    pub pipeline: vk::Pipeline,
    pub layout: vk::PipelineLayout,
    modules: [vk::ShaderModule; 2],
}

/// The host's linear colour attachment format.
pub const MESH_COLOR_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;

impl MeshPipeline {
    pub fn new(host: &Host) -> Result<MeshPipeline, String> {
        let d = &host.device;
        let module = |bytes: &[u8]| {
            let words =
                ash::util::read_spv(&mut std::io::Cursor::new(bytes)).map_err(|e| e.to_string())?;
            unsafe {
                d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
            }
            .map_err(|e| format!("vkCreateShaderModule: {e}"))
        };
        let vert = module(include_bytes!(concat!(env!("OUT_DIR"), "/mesh.vert.spv")))?;
        let frag = module(include_bytes!(concat!(env!("OUT_DIR"), "/mesh.frag.spv")))?;
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::VERTEX)
            .size(64)];
        let layout = unsafe {
            d.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default().push_constant_ranges(&ranges),
                None,
            )
        }
        .map_err(|e| format!("vkCreatePipelineLayout: {e}"))?;
        let stages = [
            vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::VERTEX)
                .module(vert)
                .name(c"main"),
            vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::FRAGMENT)
                .module(frag)
                .name(c"main"),
        ];
        let bindings = [vk::VertexInputBindingDescription::default()
            .binding(0)
            .stride(24)
            .input_rate(vk::VertexInputRate::VERTEX)];
        let attributes = [
            vk::VertexInputAttributeDescription::default()
                .location(0)
                .format(vk::Format::R32G32B32_SFLOAT)
                .offset(0),
            vk::VertexInputAttributeDescription::default()
                .location(1)
                .format(vk::Format::R32G32B32_SFLOAT)
                .offset(12),
        ];
        let vertex_input = vk::PipelineVertexInputStateCreateInfo::default()
            .vertex_binding_descriptions(&bindings)
            .vertex_attribute_descriptions(&attributes);
        let assembly = vk::PipelineInputAssemblyStateCreateInfo::default()
            .topology(vk::PrimitiveTopology::TRIANGLE_LIST);
        let viewport = vk::PipelineViewportStateCreateInfo::default()
            .viewport_count(1)
            .scissor_count(1);
        let raster = vk::PipelineRasterizationStateCreateInfo::default()
            .polygon_mode(vk::PolygonMode::FILL)
            .cull_mode(vk::CullModeFlags::NONE)
            .line_width(1.0);
        let multisample = vk::PipelineMultisampleStateCreateInfo::default()
            .rasterization_samples(vk::SampleCountFlags::TYPE_1);
        let depth = vk::PipelineDepthStencilStateCreateInfo::default()
            .depth_test_enable(true)
            .depth_write_enable(true)
            .depth_compare_op(vk::CompareOp::LESS);
        let blend_attachments = [vk::PipelineColorBlendAttachmentState::default()
            .color_write_mask(vk::ColorComponentFlags::RGBA)];
        let blend =
            vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend_attachments);
        let dynamic_states = [vk::DynamicState::VIEWPORT, vk::DynamicState::SCISSOR];
        let dynamic = vk::PipelineDynamicStateCreateInfo::default().dynamic_states(&dynamic_states);
        let color_formats = [MESH_COLOR_FORMAT];
        let mut rendering = vk::PipelineRenderingCreateInfo::default()
            .color_attachment_formats(&color_formats)
            .depth_attachment_format(DEPTH_FORMAT);
        let info = vk::GraphicsPipelineCreateInfo::default()
            .stages(&stages)
            .vertex_input_state(&vertex_input)
            .input_assembly_state(&assembly)
            .viewport_state(&viewport)
            .rasterization_state(&raster)
            .multisample_state(&multisample)
            .depth_stencil_state(&depth)
            .color_blend_state(&blend)
            .dynamic_state(&dynamic)
            .layout(layout)
            .push_next(&mut rendering);
        let pipeline =
            unsafe { d.create_graphics_pipelines(vk::PipelineCache::null(), &[info], None) }
                .map_err(|(_, e)| format!("vkCreateGraphicsPipelines: {e}"))?[0];
        Ok(MeshPipeline {
            pipeline,
            layout,
            modules: [vert, frag],
        })
    }

    pub fn destroy(self, host: &Host) {
        unsafe {
            host.device.destroy_pipeline(self.pipeline, None);
            host.device.destroy_pipeline_layout(self.layout, None);
            for m in self.modules {
                host.device.destroy_shader_module(m, None);
            }
        }
    }
}

/// The host's opaque mesh, as (position, colour) vertices of triangles: a
/// floor under the particles and a box standing in their ball, shaded per
/// face (linear colours).
pub fn mesh_vertices() -> Vec<[f32; 6]> {
    let mut out = Vec::new();
    let mut quad = |a: [f32; 3], b: [f32; 3], c: [f32; 3], d: [f32; 3], rgb: [f32; 3]| {
        for p in [a, b, c, a, c, d] {
            out.push([p[0], p[1], p[2], rgb[0], rgb[1], rgb[2]]);
        }
    };
    let y0 = -0.85;
    quad(
        [-2.5, y0, -2.5],
        [2.5, y0, -2.5],
        [2.5, y0, 2.5],
        [-2.5, y0, 2.5],
        [0.18, 0.17, 0.15],
    );
    let (lo, hi) = ([0.1, y0, 0.05], [0.75, 0.35, 0.7]);
    let shade = |k: f32| [0.55 * k, 0.42 * k, 0.25 * k];
    let (x0, x1, y1, z0, z1) = (lo[0], hi[0], hi[1], lo[2], hi[2]);
    quad(
        [x0, y1, z0],
        [x1, y1, z0],
        [x1, y1, z1],
        [x0, y1, z1],
        shade(1.0),
    ); // top
    quad(
        [x0, y0, z1],
        [x1, y0, z1],
        [x1, y1, z1],
        [x0, y1, z1],
        shade(0.8),
    ); // +z
    quad(
        [x1, y0, z0],
        [x1, y0, z1],
        [x1, y1, z1],
        [x1, y1, z0],
        shade(0.6),
    ); // +x
    quad(
        [x0, y0, z0],
        [x1, y0, z0],
        [x1, y1, z0],
        [x0, y1, z0],
        shade(0.5),
    ); // -z
    quad(
        [x0, y0, z0],
        [x0, y0, z1],
        [x0, y1, z1],
        [x0, y1, z0],
        shade(0.4),
    ); // -x
    out
}

/// What the host's depth pass gives topocast: its depth image (in
/// `DEPTH_STENCIL_READ_ONLY_OPTIMAL` once `prepare` has run) and, where it
/// drew a mesh, the colour to blend the volume over.
pub enum Opaque<'a> {
    /// Every pixel at one depth (cleared): a wall facing the camera.
    Wall(f32),
    /// The mesh through this pipeline and vertex buffer into `color`.
    Mesh {
        pipeline: &'a MeshPipeline,
        vertices: &'a HostBuffer,
        count: u32,
        color: &'a HostImage,
    },
}

/// One frame of the host: its opaque pass (or none) into `depth`, topocast's
/// cast into `out` (rgba16f) ended at that depth, `out` read back as linear
/// premultiplied RGBA, and the renderer's ray limits.
#[allow(clippy::too_many_arguments)]
pub fn cast_over(
    host: &Host,
    ctx: &topocast::Context,
    renderer: &mut topocast::embed::EmbeddedTc,
    settings: &topocast::RenderSettings,
    out: &HostImage,
    depth: &HostImage,
    opaque: Option<&Opaque>,
) -> Result<(Vec<[f32; 4]>, u32), String> {
    use topocast::embed::{HostDepth, HostTarget, OutputFormat};
    let (width, height) = (out.width, out.height);
    let readback = host.buffer(
        width as u64 * height as u64 * 8,
        vk::BufferUsageFlags::TRANSFER_DST,
        None,
    )?;
    let view_projection = view_projection(&settings.camera, width, height);
    let host_depth = HostDepth {
        view: depth.view,
        layout: vk::ImageLayout::DEPTH_STENCIL_READ_ONLY_OPTIMAL,
        view_projection,
        far_depth: 1.0,
    };
    let switches = topocast::render::tc::TcSwitches::default();
    let d = &host.device;
    let mut attempts = 0;
    let result = loop {
        attempts += 1;
        let recorded = host.submit(|cmd| unsafe {
            let barrier = |image: vk::Image, range, old, new, src, dst| {
                vk::ImageMemoryBarrier::default()
                    .src_access_mask(src)
                    .dst_access_mask(dst)
                    .old_layout(old)
                    .new_layout(new)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .image(image)
                    .subresource_range(range)
            };
            let host_to_shader = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::HOST_WRITE)
                .dst_access_mask(
                    vk::AccessFlags::SHADER_READ | vk::AccessFlags::VERTEX_ATTRIBUTE_READ,
                )];
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::HOST,
                vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::VERTEX_INPUT,
                vk::DependencyFlags::empty(),
                &host_to_shader,
                &[],
                &[],
            );
            // The opaque pass writes the depth: a clear (a wall) or the mesh.
            match opaque {
                Some(Opaque::Wall(value)) => {
                    let to_clear = [barrier(
                        depth.image,
                        depth_range(),
                        vk::ImageLayout::UNDEFINED,
                        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                        vk::AccessFlags::empty(),
                        vk::AccessFlags::TRANSFER_WRITE,
                    )];
                    d.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TOP_OF_PIPE,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::DependencyFlags::empty(),
                        &[],
                        &[],
                        &to_clear,
                    );
                    d.cmd_clear_depth_stencil_image(
                        cmd,
                        depth.image,
                        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                        &vk::ClearDepthStencilValue {
                            depth: *value,
                            stencil: 0,
                        },
                        &[depth_range()],
                    );
                    let to_read = [barrier(
                        depth.image,
                        depth_range(),
                        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                        vk::ImageLayout::DEPTH_STENCIL_READ_ONLY_OPTIMAL,
                        vk::AccessFlags::TRANSFER_WRITE,
                        vk::AccessFlags::SHADER_READ,
                    )];
                    d.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::PipelineStageFlags::COMPUTE_SHADER,
                        vk::DependencyFlags::empty(),
                        &[],
                        &[],
                        &to_read,
                    );
                }
                Some(Opaque::Mesh {
                    pipeline,
                    vertices,
                    count,
                    color,
                }) => {
                    let to_attach = [
                        barrier(
                            depth.image,
                            depth_range(),
                            vk::ImageLayout::UNDEFINED,
                            vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
                            vk::AccessFlags::empty(),
                            vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE
                                | vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_READ,
                        ),
                        barrier(
                            color.image,
                            color_range(),
                            vk::ImageLayout::UNDEFINED,
                            vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
                            vk::AccessFlags::empty(),
                            vk::AccessFlags::COLOR_ATTACHMENT_WRITE,
                        ),
                    ];
                    d.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TOP_OF_PIPE,
                        vk::PipelineStageFlags::EARLY_FRAGMENT_TESTS
                            | vk::PipelineStageFlags::LATE_FRAGMENT_TESTS
                            | vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
                        vk::DependencyFlags::empty(),
                        &[],
                        &[],
                        &to_attach,
                    );
                    let bg = topocast::render::BACKGROUND;
                    let colors = [vk::RenderingAttachmentInfo::default()
                        .image_view(color.view)
                        .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                        .load_op(vk::AttachmentLoadOp::CLEAR)
                        .store_op(vk::AttachmentStoreOp::STORE)
                        .clear_value(vk::ClearValue {
                            color: vk::ClearColorValue {
                                float32: [bg[0], bg[1], bg[2], 1.0],
                            },
                        })];
                    let depth_attachment = vk::RenderingAttachmentInfo::default()
                        .image_view(depth.view)
                        .image_layout(vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL)
                        .load_op(vk::AttachmentLoadOp::CLEAR)
                        .store_op(vk::AttachmentStoreOp::STORE)
                        .clear_value(vk::ClearValue {
                            depth_stencil: vk::ClearDepthStencilValue {
                                depth: 1.0,
                                stencil: 0,
                            },
                        });
                    let area = vk::Rect2D::default().extent(vk::Extent2D { width, height });
                    d.cmd_begin_rendering(
                        cmd,
                        &vk::RenderingInfo::default()
                            .render_area(area)
                            .layer_count(1)
                            .color_attachments(&colors)
                            .depth_attachment(&depth_attachment),
                    );
                    d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::GRAPHICS, pipeline.pipeline);
                    d.cmd_set_viewport(
                        cmd,
                        0,
                        &[vk::Viewport {
                            x: 0.0,
                            y: 0.0,
                            width: width as f32,
                            height: height as f32,
                            min_depth: 0.0,
                            max_depth: 1.0,
                        }],
                    );
                    d.cmd_set_scissor(cmd, 0, &[area]);
                    d.cmd_push_constants(
                        cmd,
                        pipeline.layout,
                        vk::ShaderStageFlags::VERTEX,
                        0,
                        bytemuck::bytes_of(&view_projection.to_cols_array()),
                    );
                    d.cmd_bind_vertex_buffers(cmd, 0, &[vertices.buffer], &[0]);
                    d.cmd_draw(cmd, *count, 1, 0, 0);
                    d.cmd_end_rendering(cmd);
                    // The depth for topocast's compute reads; the colour for the copy.
                    let after = [
                        barrier(
                            depth.image,
                            depth_range(),
                            vk::ImageLayout::DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
                            vk::ImageLayout::DEPTH_STENCIL_READ_ONLY_OPTIMAL,
                            vk::AccessFlags::DEPTH_STENCIL_ATTACHMENT_WRITE,
                            vk::AccessFlags::SHADER_READ,
                        ),
                        barrier(
                            color.image,
                            color_range(),
                            vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL,
                            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                            vk::AccessFlags::COLOR_ATTACHMENT_WRITE,
                            vk::AccessFlags::TRANSFER_READ,
                        ),
                    ];
                    d.cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::EARLY_FRAGMENT_TESTS
                            | vk::PipelineStageFlags::LATE_FRAGMENT_TESTS
                            | vk::PipelineStageFlags::COLOR_ATTACHMENT_OUTPUT,
                        vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                        vk::DependencyFlags::empty(),
                        &[],
                        &[],
                        &after,
                    );
                }
                None => {}
            }
            let to_general = [barrier(
                out.image,
                color_range(),
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::GENERAL,
                vk::AccessFlags::empty(),
                vk::AccessFlags::SHADER_WRITE,
            )];
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &to_general,
            );
            let target = HostTarget {
                image: out.view,
                format: OutputFormat::LinearF16,
                depth: opaque.map(|_| &host_depth),
            };
            renderer
                .record_to(ctx, cmd, settings, &switches, &target)
                .map_err(|e| e.to_string())?;
            let to_copy = [barrier(
                out.image,
                color_range(),
                vk::ImageLayout::GENERAL,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                vk::AccessFlags::SHADER_WRITE,
                vk::AccessFlags::TRANSFER_READ,
            )];
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &to_copy,
            );
            host.record_copy_to_host(cmd, out, &readback);
            Ok(())
        });
        if let Err(e) = recorded {
            break Err(e);
        }
        match renderer.frame_complete(ctx) {
            Ok(true) => {
                let bytes = host.read(&readback)?;
                let halves: &[u16] = bytemuck::cast_slice(&bytes);
                let pixels = halves
                    .chunks_exact(4)
                    .map(|c| [0, 1, 2, 3].map(|i| f16_to_f32(c[i])))
                    .collect();
                break Ok((pixels, attempts));
            }
            Ok(false) if attempts < 4 => continue,
            Ok(false) => break Err("the frame did not complete in 4 recordings".into()),
            Err(e) => break Err(e.to_string()),
        }
    };
    host.free_buffer(readback);
    result
}

/// A host's particles for a topocast renderer: the buffers it fills itself.
pub fn upload_particles(
    host: &Host,
    pos_h: &[[f32; 4]],
    value: &[f32],
) -> Result<(HostBuffer, HostBuffer), String> {
    let usage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER;
    let pos = host.buffer(
        (pos_h.len() * 16) as u64,
        usage,
        Some(bytemuck::cast_slice(pos_h)),
    )?;
    let val = host.buffer(
        (value.len() * 4) as u64,
        usage,
        Some(bytemuck::cast_slice(value)),
    )?;
    Ok((pos, val))
}

/// topocast's context on the host's device.
pub fn context(host: &Host) -> Result<topocast::Context, String> {
    topocast::Context::from_raw(topocast::gpu::RawHandles {
        instance: host.instance.clone(),
        physical_device: host.physical_device,
        device: host.device.clone(),
        queue: host.queue,
        queue_family: host.queue_family,
        debug_utils: host.validation,
    })
    .map_err(|e| e.to_string())
}

/// What the composited example produced.
pub struct CompositeReport {
    pub device: String,
    pub particles: usize,
    /// Pixels where the mesh hides volume that the same cast without depth shows.
    pub pixels_hidden_by_mesh: usize,
    /// Their mean row, 0 at the top (the floor and box stand below the ball's
    /// centre, so a depth read upside down would hide pixels above it).
    pub hidden_mean_row: f64,
    pub attempts: u32,
}

/// The example: the host's mesh (floor and box) rasterised with depth, the
/// particle ball cast by topocast ended at that depth into rgba16f, and the
/// volume blended over the mesh in linear space, written to `out` as sRGB.
pub fn run_composited(
    width: u32,
    height: u32,
    particles: usize,
    out: Option<&std::path::Path>,
) -> Result<CompositeReport, String> {
    use topocast::embed::{EmbeddedTc, HostParticles};
    use topocast::render::{Edge, RenderSettings};
    use topocast::{ParticleSet, TransferFunction};

    let host = Host::new()?;
    let (pos_h, value) = host_particles(particles);
    let n = pos_h.len();
    let (pos_buf, val_buf) = upload_particles(&host, &pos_h, &value)?;
    let volume = host.image(
        width,
        height,
        vk::Format::R16G16B16A16_SFLOAT,
        vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
    )?;
    let depth = host.image(
        width,
        height,
        DEPTH_FORMAT,
        vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT | vk::ImageUsageFlags::SAMPLED,
    )?;
    let color = host.image(
        width,
        height,
        MESH_COLOR_FORMAT,
        vk::ImageUsageFlags::COLOR_ATTACHMENT | vk::ImageUsageFlags::TRANSFER_SRC,
    )?;
    let vertices = mesh_vertices();
    let vertex_buf = host.buffer(
        (vertices.len() * 24) as u64,
        vk::BufferUsageFlags::VERTEX_BUFFER,
        Some(bytemuck::cast_slice(&vertices)),
    )?;
    let color_readback = host.buffer(
        width as u64 * height as u64 * 16,
        vk::BufferUsageFlags::TRANSFER_DST,
        None,
    )?;
    let pipeline = MeshPipeline::new(&host)?;
    let report = (|| -> Result<CompositeReport, String> {
        let ctx = context(&host)?;
        let set = ParticleSet {
            positions: pos_h.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            support: pos_h.iter().map(|p| p[3]).collect(),
            fields: vec![("value".into(), value.clone())],
        };
        let transfer = TransferFunction::preset("coolwarm", ParticleSet::field_range(&value))
            .map_err(|e| e.to_string())?;
        let mut camera = set.three_quarter_view();
        camera.position[1] += 0.6; // a little from above, to see the floor
        let settings = RenderSettings::for_particles(&set, camera, transfer, width, height)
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
        let opaque = Opaque::Mesh {
            pipeline: &pipeline,
            vertices: &vertex_buf,
            count: vertices.len() as u32,
            color: &color,
        };
        let (over, attempts) = cast_over(
            &host,
            &ctx,
            &mut renderer,
            &settings,
            &volume,
            &depth,
            Some(&opaque),
        )?;
        // The mesh colour (left in TRANSFER_SRC_OPTIMAL by the opaque pass).
        host.submit(|cmd| {
            host.record_copy_to_host(cmd, &color, &color_readback);
            Ok(())
        })?;
        let (through, _) = cast_over(&host, &ctx, &mut renderer, &settings, &volume, &depth, None)?;
        let mesh: Vec<[f32; 4]> =
            bytemuck::cast_slice::<u8, [f32; 4]>(&host.read(&color_readback)?).to_vec();
        let hidden: Vec<usize> = over
            .iter()
            .zip(&through)
            .enumerate()
            .filter(|(_, (o, t))| t[3] - o[3] > 0.05)
            .map(|(i, _)| i / width as usize)
            .collect();
        let pixels_hidden_by_mesh = hidden.len();
        let hidden_mean_row = hidden.iter().sum::<usize>() as f64 / hidden.len().max(1) as f64;
        if let Some(path) = out {
            // The host's blend, premultiplied: volume + (1 - alpha) * mesh, then sRGB.
            let srgb = topocast::render::linear_to_srgb8;
            let mut rgba = Vec::with_capacity(over.len() * 4);
            for (v, m) in over.iter().zip(&mesh) {
                for k in 0..3 {
                    rgba.push(srgb(v[k] + (1.0 - v[3]) * m[k]));
                }
                rgba.push(255);
            }
            image::RgbaImage::from_raw(width, height, rgba)
                .ok_or("image size")?
                .save(path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(CompositeReport {
            device: host.device_name(),
            particles: n,
            pixels_hidden_by_mesh,
            hidden_mean_row,
            attempts,
        })
    })();
    pipeline.destroy(&host);
    host.free_buffer(pos_buf);
    host.free_buffer(val_buf);
    host.free_buffer(vertex_buf);
    host.free_buffer(color_readback);
    host.free_image(volume);
    host.free_image(depth);
    host.free_image(color);
    report
}
