//! `topocast view`: an interactive window (winit, X11) presenting frames of
//! a running simulation or of a particle file through a Vulkan swapchain on
//! topocast's own device. A frame is one submission: the simulation's steps
//! (when playing), the octree (tc) or grid (basic) build, the cast, its sRGB
//! encoding into an image (`glsl/embed/present.comp`), a blit to the
//! swapchain image and the readout strip (GPU times of simulate, tree and
//! cast) copied on top.
//!
//! Mouse: left drag orbits, right drag pans, the wheel zooms. Keys: Space
//! play/pause, Right or `.` one step, M method (tc/basic), F field (files),
//! R render mode (dvr/iso/mixed, tc), T transfer-function preset, Escape or Q quits.

use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::{
    Buffer, ComputeStage, Context, ContextOptions, GpuTimer, MemoryLocation, Validation,
};
use crate::octree::{self, Octree};
use crate::render::basic::{BasicRenderer, BasicTarget};
use crate::render::grid::UniformGrid;
use crate::render::tc::{SlabShape, TcRenderer, TcSwitches, TcTarget};
use crate::render::{Edge, Method, RenderMode, RenderSettings};
use crate::sim::sph::{Simulation, SphPipelines};
use crate::{Camera, ParticleSet, TransferFunction};
use ash::vk;
use std::path::PathBuf;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::raw_window_handle::{
    HasDisplayHandle, HasWindowHandle, RawDisplayHandle, RawWindowHandle,
};
use winit::window::{Window, WindowId};

/// What `view` shows.
pub struct ViewOptions {
    /// A built-in scene (simulated) or particles loaded from a file.
    pub scene: Option<crate::sim::scenes::Scene>,
    pub particles: Option<(String, ParticleSet, String)>,
    /// A numbered sequence to play (its first frame is `particles`), with the
    /// support radius to load each with.
    pub sequence: Vec<PathBuf>,
    pub support_radius: Option<f32>,
    pub camera: Camera,
    pub transfer: TransferFunction,
    pub width: u32,
    pub height: u32,
    pub method: Method,
    /// Steps per frame while playing.
    pub steps_per_frame: u32,
    pub play: bool,
    /// Quit after this many frames (tests, screenshots).
    pub frames: Option<u32>,
    /// Save the last presented frame (read back from the swapchain image) here.
    pub screenshot: Option<PathBuf>,
    /// tc's error tolerance ([`TcSwitches::tolerance`]).
    pub tolerance: f32,
}

/// Rows of the readout strip above the image (two lines of text).
const STRIP: u32 = 36;

enum Source {
    Sim {
        sim: Simulation,
        pipes: SphPipelines,
    },
    Static {
        particles: GpuParticles,
        set: ParticleSet,
        field: usize,
    },
    Sequence {
        particles: GpuParticles,
        set: ParticleSet,
        field: String,
        files: Vec<PathBuf>,
        index: usize,
        support_radius: Option<f32>,
    },
}

impl Source {
    fn particles(&self) -> &GpuParticles {
        match self {
            Source::Sim { sim, .. } => &sim.particles,
            Source::Static { particles, .. } | Source::Sequence { particles, .. } => particles,
        }
    }
}

struct Gpu {
    ctx: Context,
    surface_fn: ash::khr::surface::Instance,
    swapchain_fn: ash::khr::swapchain::Device,
    surface: vk::SurfaceKHR,
    swapchain: vk::SwapchainKHR,
    images: Vec<vk::Image>,
    extent: vk::Extent2D,
    can_read_back: bool,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    acquired: vk::Semaphore,
    rendered: vk::Semaphore,
    fence: vk::Fence,
    frame_image: vk::Image,
    frame_view: vk::ImageView,
    frame_memory: vk::DeviceMemory,
    strip: Buffer,
    readback: Buffer,
}

/// Fields drop in order: topocast's objects, then the swapchain and its
/// surface (`gpu`), then the window the surface belongs to.
struct State {
    source: Source,
    tc: TcRenderer,
    basic: BasicRenderer,
    present: ComputeStage,
    tree: Octree,
    grid: UniformGrid,
    targets: Vec<(RenderMode, TcTarget)>,
    /// The basic method's own target (its ray state for resumable passes).
    basic_target: BasicTarget,
    timer: GpuTimer,
    settings: RenderSettings,
    method: Method,
    tolerance: f32,
    preset: usize,
    playing: bool,
    step_once: bool,
    frames: u32,
    readout: String,
    drag: Option<(MouseButton, (f64, f64))>,
    cursor: (f64, f64),
    last_report: String,
    gpu: Gpu,
    window: Window,
}

pub struct App {
    options: ViewOptions,
    state: Option<State>,
    pub error: Option<Error>,
}

impl App {
    pub fn new(options: ViewOptions) -> Self {
        App {
            options,
            state: None,
            error: None,
        }
    }
}

/// Runs the window until it is closed (or `frames` have been shown).
pub fn run(options: ViewOptions) -> Result<()> {
    let event_loop = EventLoop::new().map_err(|e| {
        Error::Unsupported(format!("no window system ({e}); run under X11 or xvfb-run"))
    })?;
    let mut app = App::new(options);
    event_loop
        .run_app(&mut app)
        .map_err(|e| Error::Unsupported(format!("window event loop: {e}")))?;
    match app.error.take() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn vkr<T>(what: &str, r: std::result::Result<T, vk::Result>) -> Result<T> {
    r.map_err(|e| Error::Unsupported(format!("{what}: {e}")))
}

fn memory_type(ctx: &Context, bits: u32, flags: vk::MemoryPropertyFlags) -> Result<u32> {
    let props = unsafe {
        ctx.instance()
            .get_physical_device_memory_properties(ctx.physical_device())
    };
    (0..props.memory_type_count)
        .find(|&i| {
            bits & (1 << i) != 0
                && props.memory_types[i as usize]
                    .property_flags
                    .contains(flags)
        })
        .ok_or_else(|| Error::Unsupported(format!("no memory type with {flags:?}")))
}

fn color_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1)
}

fn layers() -> vk::ImageSubresourceLayers {
    vk::ImageSubresourceLayers::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .layer_count(1)
}

#[allow(clippy::too_many_arguments)]
fn transition(
    d: &ash::Device,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    from: vk::ImageLayout,
    to: vk::ImageLayout,
    src: (vk::AccessFlags, vk::PipelineStageFlags),
    dst: (vk::AccessFlags, vk::PipelineStageFlags),
) {
    let barrier = [vk::ImageMemoryBarrier::default()
        .src_access_mask(src.0)
        .dst_access_mask(dst.0)
        .old_layout(from)
        .new_layout(to)
        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .image(image)
        .subresource_range(color_range())];
    unsafe {
        d.cmd_pipeline_barrier(
            cmd,
            src.1,
            dst.1,
            vk::DependencyFlags::empty(),
            &[],
            &[],
            &barrier,
        )
    };
}

impl Gpu {
    fn new(window: &Window, width: u32, height: u32) -> Result<Gpu> {
        let ctx = Context::with_options(ContextOptions {
            validation: Validation::FromEnvironment,
            adapter: None,
            presentation: true,
            nth: None,
        })?;
        let entry = ctx
            .entry()
            .ok_or_else(|| Error::Unsupported("no Vulkan entry".into()))?
            .clone();
        let instance = ctx.instance().clone();
        let display = window
            .display_handle()
            .map_err(|e| Error::Unsupported(e.to_string()))?
            .as_raw();
        let handle = window
            .window_handle()
            .map_err(|e| Error::Unsupported(e.to_string()))?
            .as_raw();
        let surface = match (display, handle) {
            (RawDisplayHandle::Xlib(d), RawWindowHandle::Xlib(w)) => {
                let f = ash::khr::xlib_surface::Instance::new(&entry, &instance);
                let dpy = d
                    .display
                    .map(|p| p.as_ptr())
                    .unwrap_or(std::ptr::null_mut());
                vkr("vkCreateXlibSurfaceKHR", unsafe {
                    f.create_xlib_surface(
                        &vk::XlibSurfaceCreateInfoKHR::default()
                            .dpy(dpy.cast())
                            .window(w.window),
                        None,
                    )
                })?
            }
            (RawDisplayHandle::Xcb(d), RawWindowHandle::Xcb(w)) => {
                let f = ash::khr::xcb_surface::Instance::new(&entry, &instance);
                let conn = d
                    .connection
                    .map(|p| p.as_ptr())
                    .unwrap_or(std::ptr::null_mut());
                vkr("vkCreateXcbSurfaceKHR", unsafe {
                    f.create_xcb_surface(
                        &vk::XcbSurfaceCreateInfoKHR::default()
                            .connection(conn)
                            .window(w.window.get()),
                        None,
                    )
                })?
            }
            _ => {
                return Err(Error::Unsupported(
                    "view presents to X11 windows only".into(),
                ))
            }
        };
        let surface_fn = ash::khr::surface::Instance::new(&entry, &instance);
        let pd = ctx.physical_device();
        let ok = vkr("surface support", unsafe {
            surface_fn.get_physical_device_surface_support(pd, ctx.queue_family(), surface)
        })?;
        if !ok {
            return Err(Error::Unsupported(
                "the compute queue cannot present to this window".into(),
            ));
        }
        let caps = vkr("surface capabilities", unsafe {
            surface_fn.get_physical_device_surface_capabilities(pd, surface)
        })?;
        let formats = vkr("surface formats", unsafe {
            surface_fn.get_physical_device_surface_formats(pd, surface)
        })?;
        let format = formats
            .iter()
            .find(|f| {
                matches!(
                    f.format,
                    vk::Format::B8G8R8A8_UNORM | vk::Format::R8G8B8A8_UNORM
                )
            })
            .copied()
            .ok_or_else(|| Error::Unsupported("the window offers no 8-bit UNORM format".into()))?;
        let modes = vkr("present modes", unsafe {
            surface_fn.get_physical_device_surface_present_modes(pd, surface)
        })?;
        let mode = [vk::PresentModeKHR::MAILBOX, vk::PresentModeKHR::IMMEDIATE]
            .into_iter()
            .find(|m| modes.contains(m))
            .unwrap_or(vk::PresentModeKHR::FIFO);
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width,
                height: height + STRIP,
            }
        };
        let can_read_back = caps
            .supported_usage_flags
            .contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let mut usage = vk::ImageUsageFlags::TRANSFER_DST;
        if can_read_back {
            usage |= vk::ImageUsageFlags::TRANSFER_SRC;
        }
        let count = (caps.min_image_count + 1).min(if caps.max_image_count > 0 {
            caps.max_image_count
        } else {
            u32::MAX
        });
        let swapchain_fn = ash::khr::swapchain::Device::new(&instance, ctx.device());
        let swapchain = vkr("vkCreateSwapchainKHR", unsafe {
            swapchain_fn.create_swapchain(
                &vk::SwapchainCreateInfoKHR::default()
                    .surface(surface)
                    .min_image_count(count)
                    .image_format(format.format)
                    .image_color_space(format.color_space)
                    .image_extent(extent)
                    .image_array_layers(1)
                    .image_usage(usage)
                    .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
                    .pre_transform(caps.current_transform)
                    .composite_alpha(vk::CompositeAlphaFlagsKHR::OPAQUE)
                    .present_mode(mode)
                    .clipped(true),
                None,
            )
        })?;
        let images = vkr("swapchain images", unsafe {
            swapchain_fn.get_swapchain_images(swapchain)
        })?;
        let d = ctx.device();
        let pool = vkr("command pool", unsafe {
            d.create_command_pool(
                &vk::CommandPoolCreateInfo::default()
                    .queue_family_index(ctx.queue_family())
                    .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER),
                None,
            )
        })?;
        let cmd = vkr("command buffer", unsafe {
            d.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        })?[0];
        let acquired = vkr("semaphore", unsafe {
            d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
        })?;
        let rendered = vkr("semaphore", unsafe {
            d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
        })?;
        let fence = vkr("fence", unsafe {
            d.create_fence(&vk::FenceCreateInfo::default(), None)
        })?;
        // The cast's image (the present pass writes it, a blit copies it to the window).
        let frame_image = vkr("vkCreateImage", unsafe {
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
        })?;
        let req = unsafe { d.get_image_memory_requirements(frame_image) };
        let kind = memory_type(
            &ctx,
            req.memory_type_bits,
            vk::MemoryPropertyFlags::DEVICE_LOCAL,
        )?;
        let frame_memory = vkr("vkAllocateMemory", unsafe {
            d.allocate_memory(
                &vk::MemoryAllocateInfo::default()
                    .allocation_size(req.size)
                    .memory_type_index(kind),
                None,
            )
        })?;
        vkr("vkBindImageMemory", unsafe {
            d.bind_image_memory(frame_image, frame_memory, 0)
        })?;
        let frame_view = vkr("vkCreateImageView", unsafe {
            d.create_image_view(
                &vk::ImageViewCreateInfo::default()
                    .image(frame_image)
                    .view_type(vk::ImageViewType::TYPE_2D)
                    .format(vk::Format::R8G8B8A8_UNORM)
                    .subresource_range(color_range()),
                None,
            )
        })?;
        ctx.name_object(frame_image, "view frame image");
        let strip = ctx.create_buffer(
            "view readout strip",
            extent.width as u64 * STRIP as u64 * 4,
            vk::BufferUsageFlags::TRANSFER_SRC,
            MemoryLocation::CpuToGpu,
        )?;
        let readback = ctx.create_buffer(
            "view screenshot",
            extent.width as u64 * extent.height as u64 * 4,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        Ok(Gpu {
            ctx,
            surface_fn,
            swapchain_fn,
            surface,
            swapchain,
            images,
            extent,
            can_read_back,
            pool,
            cmd,
            acquired,
            rendered,
            fence,
            frame_image,
            frame_view,
            frame_memory,
            strip,
            readback,
        })
    }
}

impl Drop for Gpu {
    fn drop(&mut self) {
        let d = self.ctx.device();
        unsafe {
            let _ = d.device_wait_idle();
            d.destroy_fence(self.fence, None);
            d.destroy_semaphore(self.acquired, None);
            d.destroy_semaphore(self.rendered, None);
            d.destroy_command_pool(self.pool, None);
            d.destroy_image_view(self.frame_view, None);
            d.destroy_image(self.frame_image, None);
            d.free_memory(self.frame_memory, None);
            self.swapchain_fn.destroy_swapchain(self.swapchain, None);
            self.surface_fn.destroy_surface(self.surface, None);
        }
    }
}

impl State {
    fn new(window: Window, options: &mut ViewOptions) -> Result<State> {
        let gpu = Gpu::new(&window, options.width, options.height)?;
        let ctx = &gpu.ctx;
        let (source, initial) = if let Some(scene) = options.scene.take() {
            let pipes = SphPipelines::new(ctx)?;
            let sim = Simulation::new(ctx, &scene.particles, scene.sim.clone(), u32::MAX / 2)?;
            (Source::Sim { sim, pipes }, scene.particles)
        } else {
            let (_, set, field) = options
                .particles
                .take()
                .ok_or_else(|| Error::Invalid("view needs --scene or --input".into()))?;
            let index = set
                .fields
                .iter()
                .position(|(n, _)| *n == field)
                .unwrap_or(0);
            let values = set.select_field(Some(&field))?.1.to_vec();
            let particles = GpuParticles::upload(ctx, &set, &values)?;
            if options.sequence.len() > 1 {
                let files = std::mem::take(&mut options.sequence);
                (
                    Source::Sequence {
                        particles,
                        set: set.clone(),
                        field,
                        files,
                        index: 0,
                        support_radius: options.support_radius,
                    },
                    set,
                )
            } else {
                (
                    Source::Static {
                        particles,
                        set: set.clone(),
                        field: index,
                    },
                    set,
                )
            }
        };
        let capacity = match &source {
            Source::Sim { sim, .. } => sim.capacity,
            Source::Static { particles, .. } | Source::Sequence { particles, .. } => {
                particles.count
            }
        };
        let tc = TcRenderer::new(ctx)?;
        let mut tree = Octree::new(
            ctx,
            octree::Capacities::initial(capacity, octree::DEFAULT_MAX_DEPTH),
        )?;
        let mut timer = GpuTimer::new(ctx, 16)?;
        tc.octree
            .build(ctx, source.particles(), &mut tree, &mut timer)?;
        let settings = RenderSettings::for_particles(
            &initial,
            options.camera,
            options.transfer.clone(),
            options.width,
            options.height,
        )
        .with_edge(Edge::Soft, &initial);
        let preset = crate::data::transfer::PRESETS
            .iter()
            .position(|p| *p == "coolwarm")
            .unwrap_or(0);
        Ok(State {
            window,
            source,
            basic: BasicRenderer::new(ctx)?,
            present: ComputeStage::new(ctx, "embed/present", &[])?,
            grid: UniformGrid::new(ctx, capacity)?,
            targets: Vec::new(),
            basic_target: BasicTarget::new(ctx, settings.width, settings.height)?,
            timer,
            tc,
            tree,
            settings,
            method: options.method,
            tolerance: options.tolerance,
            preset,
            playing: options.play,
            step_once: false,
            frames: 0,
            readout: String::new(),
            drag: None,
            cursor: (0.0, 0.0),
            last_report: String::new(),
            gpu,
        })
    }

    fn target(&mut self, mode: RenderMode) -> Result<usize> {
        if let Some(i) = self.targets.iter().position(|(m, _)| *m == mode) {
            return Ok(i);
        }
        let t = TcTarget::new(
            &self.gpu.ctx,
            self.settings.width,
            self.settings.height,
            SlabShape::default().edge,
            mode,
        )?;
        self.targets.push((mode, t));
        Ok(self.targets.len() - 1)
    }

    /// Records, submits and presents one frame; returns the swapchain image index.
    fn draw(&mut self, screenshot: Option<&PathBuf>) -> Result<()> {
        let mode = if self.method == Method::Basic {
            RenderMode::Dvr
        } else {
            self.settings.mode
        };
        let ti = self.target(mode)?;
        let advance = self.playing || self.step_once;
        if advance {
            self.next_sequence_frame()?;
        }
        let steps = match (&self.source, advance) {
            (Source::Sim { .. }, true) => 1u32.max(if self.step_once {
                1
            } else {
                STEPS_WHILE_PLAYING
            }),
            _ => 0,
        };
        self.step_once = false;
        let plan = match &mut self.source {
            Source::Sim { sim, .. } if steps > 0 => Some(sim.plan_steps(steps)),
            _ => None,
        };
        // The readout strip (last frame's times), in the window's byte order (grey text: any order).
        let strip = crate::app::charts::text_strip(self.gpu.extent.width, STRIP, &self.readout)?;
        if let Some(m) = self.gpu.strip.mapped_mut() {
            let n = strip.len().min(m.len());
            m[..n].copy_from_slice(&strip[..n]);
        }
        let gpu = &self.gpu;
        let ctx = &gpu.ctx;
        let d = ctx.device();
        let (index, _) = vkr("vkAcquireNextImageKHR", unsafe {
            gpu.swapchain_fn.acquire_next_image(
                gpu.swapchain,
                u64::MAX,
                gpu.acquired,
                vk::Fence::null(),
            )
        })?;
        let swap = gpu.images[index as usize];
        let cmd = gpu.cmd;
        vkr("reset", unsafe {
            d.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
        })?;
        vkr("begin", unsafe {
            d.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
        })?;
        let timer = &mut self.timer;
        timer.begin(cmd);
        timer.mark(cmd, "start");
        if let (Source::Sim { sim, pipes }, Some(plan)) = (&self.source, &plan) {
            sim.record_reset_maxima(ctx, cmd);
            sim.record_plan(ctx, pipes, cmd, plan);
        }
        timer.mark(cmd, "simulate");
        let target = &self.targets[ti].1;
        let particles = self.source.particles();
        let switches = TcSwitches {
            tolerance: self.tolerance,
            ..TcSwitches::default()
        };
        if self.method == Method::Basic {
            // One submission per frame, with as many passes as tc's (a frame
            // that needs more shows what they reached).
            let bt = &self.basic_target;
            bt.frame.record_update(ctx, cmd, &self.settings)?;
            ctx.compute_barrier(cmd);
            self.basic.grid.record(ctx, cmd, particles, &self.grid);
            self.basic.record_cast(
                ctx,
                cmd,
                particles,
                &self.grid,
                bt,
                0,
                crate::embed::EMBED_PASSES,
            );
            timer.mark(cmd, "tree");
            timer.mark(cmd, "cast");
        } else {
            self.tc
                .record_frame_setup(ctx, cmd, target, &self.settings, &switches)?;
            self.tc.octree.record(ctx, cmd, particles, &self.tree, None);
            timer.mark(cmd, "tree");
            let stage = self.tc.variant(
                ctx,
                &switches,
                mode,
                self.settings.kernel,
                self.settings.interpolant,
                self.settings.camera.ortho,
                self.tree.entry_copies,
                self.settings.width as u64 * self.settings.height as u64,
            )?;
            self.tc.record_cast(
                ctx,
                cmd,
                particles,
                &self.tree,
                target,
                &stage,
                0,
                crate::embed::EMBED_PASSES,
            );
            timer.mark(cmd, "cast");
        }
        let (w, h) = (self.settings.width, self.settings.height);
        transition(
            d,
            cmd,
            gpu.frame_image,
            vk::ImageLayout::UNDEFINED,
            vk::ImageLayout::GENERAL,
            (
                vk::AccessFlags::empty(),
                vk::PipelineStageFlags::TOP_OF_PIPE,
            ),
            (
                vk::AccessFlags::SHADER_WRITE,
                vk::PipelineStageFlags::COMPUTE_SHADER,
            ),
        );
        let frame = if self.method == Method::Basic {
            &self.basic_target.frame
        } else {
            &target.frame
        };
        crate::embed::record_present(&self.present, cmd, frame, gpu.frame_view);
        transition(
            d,
            cmd,
            gpu.frame_image,
            vk::ImageLayout::GENERAL,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            (
                vk::AccessFlags::SHADER_WRITE,
                vk::PipelineStageFlags::COMPUTE_SHADER,
            ),
            (
                vk::AccessFlags::TRANSFER_READ,
                vk::PipelineStageFlags::TRANSFER,
            ),
        );
        transition(
            d,
            cmd,
            swap,
            vk::ImageLayout::UNDEFINED,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            (
                vk::AccessFlags::empty(),
                vk::PipelineStageFlags::TOP_OF_PIPE,
            ),
            (
                vk::AccessFlags::TRANSFER_WRITE,
                vk::PipelineStageFlags::TRANSFER,
            ),
        );
        let ext = gpu.extent;
        let (bw, bh) = (
            w.min(ext.width) as i32,
            h.min(ext.height.saturating_sub(STRIP)) as i32,
        );
        let blit = [vk::ImageBlit::default()
            .src_subresource(layers())
            .src_offsets([vk::Offset3D::default(), vk::Offset3D { x: bw, y: bh, z: 1 }])
            .dst_subresource(layers())
            .dst_offsets([
                vk::Offset3D {
                    x: 0,
                    y: STRIP as i32,
                    z: 0,
                },
                vk::Offset3D {
                    x: bw,
                    y: STRIP as i32 + bh,
                    z: 1,
                },
            ])];
        unsafe {
            d.cmd_blit_image(
                cmd,
                gpu.frame_image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                swap,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &blit,
                vk::Filter::NEAREST,
            );
            let region = [vk::BufferImageCopy::default()
                .image_subresource(layers())
                .image_extent(vk::Extent3D {
                    width: ext.width,
                    height: STRIP.min(ext.height),
                    depth: 1,
                })];
            d.cmd_copy_buffer_to_image(
                cmd,
                gpu.strip.raw(),
                swap,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &region,
            );
        }
        let mut layout = vk::ImageLayout::TRANSFER_DST_OPTIMAL;
        if screenshot.is_some() && gpu.can_read_back {
            transition(
                d,
                cmd,
                swap,
                layout,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                (
                    vk::AccessFlags::TRANSFER_WRITE,
                    vk::PipelineStageFlags::TRANSFER,
                ),
                (
                    vk::AccessFlags::TRANSFER_READ,
                    vk::PipelineStageFlags::TRANSFER,
                ),
            );
            layout = vk::ImageLayout::TRANSFER_SRC_OPTIMAL;
            let region = [vk::BufferImageCopy::default()
                .image_subresource(layers())
                .image_extent(vk::Extent3D {
                    width: ext.width,
                    height: ext.height,
                    depth: 1,
                })];
            unsafe { d.cmd_copy_image_to_buffer(cmd, swap, layout, gpu.readback.raw(), &region) };
        }
        transition(
            d,
            cmd,
            swap,
            layout,
            vk::ImageLayout::PRESENT_SRC_KHR,
            (
                vk::AccessFlags::TRANSFER_WRITE | vk::AccessFlags::TRANSFER_READ,
                vk::PipelineStageFlags::TRANSFER,
            ),
            (
                vk::AccessFlags::empty(),
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
            ),
        );
        vkr("end", unsafe { d.end_command_buffer(cmd) })?;
        let waits = [gpu.acquired];
        let stages = [vk::PipelineStageFlags::TRANSFER];
        let cmds = [cmd];
        let signals = [gpu.rendered];
        let submit = [vk::SubmitInfo::default()
            .wait_semaphores(&waits)
            .wait_dst_stage_mask(&stages)
            .command_buffers(&cmds)
            .signal_semaphores(&signals)];
        vkr("vkQueueSubmit", unsafe {
            d.queue_submit(ctx.queue(), &submit, gpu.fence)
        })?;
        let swapchains = [gpu.swapchain];
        let indices = [index];
        let present = vk::PresentInfoKHR::default()
            .wait_semaphores(&signals)
            .swapchains(&swapchains)
            .image_indices(&indices);
        let presented = unsafe { gpu.swapchain_fn.queue_present(ctx.queue(), &present) };
        vkr("vkWaitForFences", unsafe {
            d.wait_for_fences(&[gpu.fence], true, u64::MAX)
        })?;
        vkr("vkResetFences", unsafe { d.reset_fences(&[gpu.fence]) })?;
        match presented {
            Ok(_) | Err(vk::Result::SUBOPTIMAL_KHR) => {}
            Err(e) => return Err(Error::Unsupported(format!("vkQueuePresentKHR: {e}"))),
        }
        self.frames += 1;
        // This frame's times and the solver's status for the next readout.
        let t = self.timer.read()?;
        let ms = |n: &str| {
            t.iter()
                .filter(|(k, _)| k == n)
                .map(|(_, v)| v)
                .sum::<f64>()
        };
        let sim_text = match &mut self.source {
            Source::Sim { sim, .. } => {
                match sim.report(&self.gpu.ctx) {
                    Ok(r) => {
                        self.last_report = format!(
                            "step {} t={:.3}s {} particles",
                            sim.step,
                            sim.time(),
                            r.particles
                        )
                    }
                    Err(e) => {
                        self.playing = false;
                        self.last_report = format!("stopped: {e}");
                    }
                }
                self.last_report.clone()
            }
            Source::Static { set, field, .. } => format!(
                "{} particles, field {}",
                set.len(),
                set.fields.get(*field).map(|f| f.0.as_str()).unwrap_or("?")
            ),
            Source::Sequence {
                set,
                field,
                files,
                index,
                ..
            } => format!(
                "frame {}/{} {} | {} particles, field {field}",
                *index + 1,
                files.len(),
                files[*index]
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                set.len()
            ),
        };
        self.readout = format!(
            "simulate {:.1} ms | tree {:.1} ms | cast {:.1} ms\n{} {} {} | {} | {}",
            ms("simulate"),
            ms("tree"),
            ms("cast"),
            self.method.name(),
            format!("{:?}", self.settings.mode).to_lowercase(),
            crate::data::transfer::PRESETS[self.preset],
            sim_text,
            if self.playing { "playing" } else { "paused" }
        );
        self.window.set_title(&format!(
            "topocast view - {}",
            self.readout.replace('\n', " | ")
        ));
        // A tree that outgrew its buffers is grown for the next frame.
        self.tree.grow_if_overflowed(&self.gpu.ctx)?;
        if let Some(path) = screenshot {
            self.save_screenshot(path)?;
        }
        Ok(())
    }

    /// A sequence's next file, loaded and uploaded (the tree and grid grow when it has more particles).
    fn next_sequence_frame(&mut self) -> Result<()> {
        let ctx = &self.gpu.ctx;
        let Source::Sequence {
            particles,
            set,
            field,
            files,
            index,
            support_radius,
        } = &mut self.source
        else {
            return Ok(());
        };
        *index = (*index + 1) % files.len();
        let next = ParticleSet::load_with(
            &files[*index],
            &crate::data::formats::LoadOptions {
                support_radius: *support_radius,
            },
        )?;
        let values = next.select_field(Some(field))?.1.to_vec();
        *particles = GpuParticles::upload(ctx, &next, &values)?;
        *set = next;
        let n = particles.count;
        if n > self.tree.capacities.particles {
            self.tree = Octree::new(
                ctx,
                octree::Capacities::initial(n, octree::DEFAULT_MAX_DEPTH),
            )?;
            self.tc
                .octree
                .build(ctx, particles, &mut self.tree, &mut self.timer)?;
        }
        if n > self.grid.capacity {
            self.grid = UniformGrid::new(ctx, n)?;
        }
        Ok(())
    }

    fn save_screenshot(&self, path: &PathBuf) -> Result<()> {
        let gpu = &self.gpu;
        let (w, h) = (gpu.extent.width, gpu.extent.height);
        if !gpu.can_read_back {
            return Err(Error::Unsupported(
                "this window's images cannot be read back".into(),
            ));
        }
        let mut rgba: Vec<u8> = gpu
            .readback
            .mapped()
            .ok_or_else(|| Error::Unsupported("the screenshot buffer is not mapped".into()))?
            [..(w * h * 4) as usize]
            .to_vec();
        // Swapchain images are BGRA on most drivers: swap to RGBA when so.
        let formats = unsafe {
            gpu.surface_fn
                .get_physical_device_surface_formats(gpu.ctx.physical_device(), gpu.surface)
        }
        .unwrap_or_default();
        if formats
            .iter()
            .any(|f| f.format == vk::Format::B8G8R8A8_UNORM)
        {
            for p in rgba.chunks_exact_mut(4) {
                p.swap(0, 2);
            }
        }
        for p in rgba.chunks_exact_mut(4) {
            p[3] = 255;
        }
        let img = image::RgbaImage::from_raw(w, h, rgba)
            .ok_or_else(|| Error::Invalid("screenshot size".into()))?;
        img.save(path)
            .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))
    }

    fn orbit(&mut self, dx: f64, dy: f64) {
        let c = &mut self.settings.camera;
        let target = glam::DVec3::from(c.target);
        let eye = glam::DVec3::from(c.position);
        let up = glam::DVec3::from(c.up).normalize_or(glam::DVec3::Y);
        let d = eye - target;
        let right = d.cross(up).normalize_or(glam::DVec3::X);
        let yaw = glam::DQuat::from_axis_angle(up, -dx * 0.008);
        let mut nd = yaw * d;
        let pitched = glam::DQuat::from_axis_angle(right, -dy * 0.008) * nd;
        if pitched.normalize().dot(up).abs() < 0.98 {
            nd = pitched;
        }
        let eye = target + nd;
        c.position = eye.to_array();
    }

    fn pan(&mut self, dx: f64, dy: f64) {
        let c = &mut self.settings.camera;
        let target = glam::DVec3::from(c.target);
        let eye = glam::DVec3::from(c.position);
        let up = glam::DVec3::from(c.up).normalize_or(glam::DVec3::Y);
        let d = eye - target;
        let right = up.cross(d).normalize_or(glam::DVec3::X);
        let view_up = d.cross(right).normalize_or(up);
        let shift = (right * -dx + view_up * dy) * d.length() * 0.0015;
        let (t, e) = (target + shift, eye + shift);
        c.target = t.to_array();
        c.position = e.to_array();
    }

    fn zoom(&mut self, steps: f64) {
        let c = &mut self.settings.camera;
        let target = glam::DVec3::from(c.target);
        let eye = glam::DVec3::from(c.position);
        let e = target + (eye - target) * 0.9f64.powf(steps);
        c.position = e.to_array();
    }

    fn key(&mut self, key: &Key) -> Result<bool> {
        match key {
            Key::Named(NamedKey::Escape) => return Ok(false),
            Key::Named(NamedKey::Space) => self.playing = !self.playing,
            Key::Named(NamedKey::ArrowRight) => self.step_once = true,
            Key::Character(c) => match c.as_str() {
                "q" => return Ok(false),
                "." => self.step_once = true,
                "m" => {
                    self.method = if self.method == Method::Tc {
                        Method::Basic
                    } else {
                        Method::Tc
                    }
                }
                "r" => {
                    let next = match self.settings.mode {
                        RenderMode::Dvr => RenderMode::Iso,
                        RenderMode::Iso => RenderMode::Mixed,
                        RenderMode::Mixed | RenderMode::Mip => RenderMode::Dvr,
                    };
                    let domain = self.settings.transfer.domain;
                    self.settings = self
                        .settings
                        .clone()
                        .with_mode(next, Some(0.5 * (domain[0] + domain[1])));
                }
                "t" => {
                    self.preset = (self.preset + 1) % crate::data::transfer::PRESETS.len();
                    let domain = self.settings.transfer.domain;
                    self.settings.transfer = TransferFunction::preset(
                        crate::data::transfer::PRESETS[self.preset],
                        domain,
                    )?;
                }
                "f" => {
                    if let Source::Static {
                        particles,
                        set,
                        field,
                    } = &mut self.source
                    {
                        *field = (*field + 1) % set.fields.len().max(1);
                        let values = &set.fields[*field].1;
                        self.gpu.ctx.write_buffer(
                            &particles.value,
                            0,
                            bytemuck::cast_slice(values),
                        )?;
                        let domain = ParticleSet::field_range(values);
                        self.settings.transfer = TransferFunction::preset(
                            crate::data::transfer::PRESETS[self.preset],
                            domain,
                        )?;
                    }
                }
                _ => {}
            },
            _ => {}
        }
        Ok(true)
    }
}

/// Steps per frame while a simulation plays.
const STEPS_WHILE_PLAYING: u32 = 2;

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.state.is_some() {
            return;
        }
        let attrs = Window::default_attributes()
            .with_title("topocast view")
            .with_resizable(false)
            .with_inner_size(winit::dpi::PhysicalSize::new(
                self.options.width,
                self.options.height + STRIP,
            ));
        let made = el
            .create_window(attrs)
            .map_err(|e| Error::Unsupported(format!("window: {e}")))
            .and_then(|w| State::new(w, &mut self.options));
        match made {
            Ok(s) => {
                s.window.request_redraw();
                self.state = Some(s);
            }
            Err(e) => {
                self.error = Some(e);
                el.exit();
            }
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(state) = self.state.as_mut() else {
            return;
        };
        let result: Result<bool> = (|| {
            match event {
                WindowEvent::CloseRequested => return Ok(false),
                WindowEvent::RedrawRequested => {
                    let last = self
                        .options
                        .frames
                        .map(|n| state.frames + 1 >= n)
                        .unwrap_or(false);
                    let shot = if last {
                        self.options.screenshot.as_ref()
                    } else {
                        None
                    };
                    state.draw(shot)?;
                    if last {
                        return Ok(false);
                    }
                    state.window.request_redraw();
                }
                WindowEvent::KeyboardInput { event, .. }
                    if event.state == ElementState::Pressed =>
                {
                    let keep_open = state.key(&event.logical_key)?;
                    if !keep_open {
                        return Ok(false);
                    }
                }
                WindowEvent::MouseInput {
                    state: s, button, ..
                } => {
                    state.drag = if s == ElementState::Pressed {
                        Some((button, state.cursor))
                    } else {
                        None
                    };
                }
                WindowEvent::CursorMoved { position, .. } => {
                    let p = (position.x, position.y);
                    if let Some((button, from)) = state.drag {
                        let (dx, dy) = (p.0 - from.0, p.1 - from.1);
                        match button {
                            MouseButton::Left => state.orbit(dx, dy),
                            MouseButton::Right | MouseButton::Middle => state.pan(dx, dy),
                            _ => {}
                        }
                        state.drag = Some((button, p));
                    }
                    state.cursor = p;
                }
                WindowEvent::MouseWheel { delta, .. } => {
                    let steps = match delta {
                        MouseScrollDelta::LineDelta(_, y) => y as f64,
                        MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                    };
                    state.zoom(steps);
                }
                _ => {}
            }
            Ok(true)
        })();
        match result {
            Ok(true) => {}
            Ok(false) => {
                let messages = state.gpu.ctx.validation_messages();
                if !messages.is_empty() {
                    self.error = Some(Error::Unsupported(format!(
                        "{} Vulkan validation message(s):\n{}",
                        messages.len(),
                        messages.join("\n")
                    )));
                }
                self.state = None;
                el.exit();
            }
            Err(e) => {
                self.error = Some(e);
                self.state = None;
                el.exit();
            }
        }
    }

    fn about_to_wait(&mut self, _el: &ActiveEventLoop) {
        if let Some(s) = &self.state {
            s.window.request_redraw();
        }
    }
}
