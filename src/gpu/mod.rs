//! The Vulkan compute core: instance and device (own or a host's), the
//! allocator, validation, debug names, one-shot submissions and timestamps.
//!
//! Required of the device (own or borrowed): Vulkan 1.2, a compute queue,
//! subgroup operations basic, vote, arithmetic, ballot and shuffle in compute shaders, and
//! `VK_KHR_push_descriptor`. Optional: `VK_EXT_debug_utils` on the instance
//! (object names, validation messages), subgroup size control (full
//! subgroups are then requested for every pipeline).

pub mod bounds;
pub mod buffer;
pub mod pipeline;
mod pipeline_cache;
pub mod reflect;
pub mod scan;
pub mod shaders;
pub mod sort;
pub mod timer;
pub mod types;

pub use buffer::{Buffer, MemoryLocation};
pub use pipeline::ComputeStage;
pub use timer::GpuTimer;

use crate::error::{Error, Result, VkResultExt};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr, CString};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};

/// Environment variable that turns on `VK_LAYER_KHRONOS_validation`:
/// `1` for the core checks, `sync` for core and synchronization validation.
pub const VALIDATION_ENV: &str = "TOPOCAST_VALIDATION";
/// Environment variable that picks an adapter whose name contains its value
/// (case-insensitive), e.g. `TOPOCAST_ADAPTER=llvmpipe`.
pub const ADAPTER_ENV: &str = "TOPOCAST_ADAPTER";

/// A smaller `maxStorageBufferRange` than the device's (bytes, at least
/// 65,536), so that the paths of sets too large for one binding (tc's k-d
/// chunks) run at test sizes: `TOPOCAST_MAX_STORAGE_BUFFER_RANGE=1048576`.
pub const BINDING_LIMIT_ENV: &str = "TOPOCAST_MAX_STORAGE_BUFFER_RANGE";

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Whether to load the validation layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Validation {
    /// As `TOPOCAST_VALIDATION` says (off when unset).
    #[default]
    FromEnvironment,
    /// No validation layer, whatever the environment says.
    Off,
    /// Core validation if the layer is installed, silently off otherwise.
    IfAvailable,
    /// Core and synchronization validation if the layer is installed.
    SyncIfAvailable,
}

/// How [`Context::with_options`] creates topocast's own instance and device.
#[derive(Clone, Debug, Default)]
pub struct ContextOptions {
    /// Whether to load `VK_LAYER_KHRONOS_validation`.
    pub validation: Validation,
    /// Substring of the adapter name to pick; `None` reads `TOPOCAST_ADAPTER`.
    pub adapter: Option<String>,
    /// Also enable presentation to X11 windows: the instance extensions
    /// `VK_KHR_surface` with `VK_KHR_xlib_surface` and `VK_KHR_xcb_surface`
    /// (those offered) and the device extension `VK_KHR_swapchain` (`topocast view`).
    pub presentation: bool,
    /// Which of the qualifying adapters of the best kind (discrete before
    /// integrated, ..., CPU last) to take, modulo their count: an MPI rank's
    /// local rank, so that the ranks of one node share its GPUs out. `None`:
    /// the first.
    pub nth: Option<usize>,
}

/// What the device is and what limits the kernels must respect.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DeviceInfo {
    /// Adapter name as the driver reports it (what `TOPOCAST_ADAPTER` matches).
    pub name: String,
    /// Driver name from `VkPhysicalDeviceDriverProperties`, e.g. `llvmpipe`.
    pub driver_name: String,
    /// Driver version details from `VkPhysicalDeviceDriverProperties`.
    pub driver_info: String,
    /// `discrete GPU`, `integrated GPU`, `virtual GPU`, `CPU` or `other`.
    pub device_type: String,
    /// Vulkan version the device supports, as `major.minor.patch`.
    pub api_version: String,
    /// PCI vendor ID (0x10de NVIDIA, 0x1002 AMD, 0x8086 Intel, 0x10005 Mesa).
    pub vendor_id: u32,
    /// Default subgroup size in invocations (`VkPhysicalDeviceSubgroupProperties`).
    pub subgroup_size: u32,
    /// Smallest subgroup size with subgroup size control; `subgroup_size` without.
    pub min_subgroup_size: u32,
    /// Largest subgroup size with subgroup size control; `subgroup_size` without.
    pub max_subgroup_size: u32,
    /// Subgroup size control and `computeFullSubgroups` are supported, so pipelines
    /// request full subgroups.
    pub full_subgroups: bool,
    /// `maxComputeSharedMemorySize`: shared (workgroup) memory per workgroup, bytes.
    pub max_shared_memory_bytes: u32,
    /// `maxComputeWorkGroupInvocations`: invocations per workgroup.
    pub max_workgroup_invocations: u32,
    /// `maxComputeWorkGroupCount`: workgroups per dispatch along x, y and z.
    pub max_workgroup_count: [u32; 3],
    /// `maxStorageBufferRange`: largest storage buffer binding, bytes.
    pub max_storage_buffer_range: u32,
    /// `maxTexelBufferElements`: largest texel buffer, elements.
    pub max_texel_buffer_elements: u32,
    /// `maxPushConstantsSize`: push constant space, bytes.
    pub max_push_constant_bytes: u32,
    /// Nanoseconds per timestamp tick (`timestampPeriod`).
    pub timestamp_period_ns: f32,
    /// The compute queue family writes timestamps (valid bits and
    /// `timestampComputeAndGraphics`), so [`GpuTimer`] can measure.
    pub timestamps: bool,
    /// The device offers `VK_KHR_pipeline_executable_properties` (enabled or not).
    pub pipeline_executable_properties: bool,
    /// VK_KHR_pipeline_executable_properties is enabled on this device (only
    /// on devices topocast creates itself), so pipelines can report registers.
    pub pipeline_statistics: bool,
}

pub(crate) struct Shared {
    _entry: Option<ash::Entry>,
    pub instance: ash::Instance,
    #[allow(dead_code)] // kept for embedders' diagnostics and later stages
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    #[allow(dead_code)]
    pub queue_family: u32,
    pub allocator: ManuallyDrop<Mutex<Allocator>>,
    pub push_descriptor: ash::khr::push_descriptor::Device,
    debug_names: Option<ash::ext::debug_utils::Device>,
    messenger: Option<(
        ash::ext::debug_utils::Instance,
        vk::DebugUtilsMessengerEXT,
        *const Mutex<Vec<String>>,
    )>,
    /// Held while recording, submitting and waiting: Vulkan requires external
    /// synchronisation of the pool and the queue.
    command_pool: Mutex<vk::CommandPool>,
    owns_device: bool,
    pub info: DeviceInfo,
    /// Bytes topocast may allocate on this device ([`Context::set_memory_limit`]).
    pub memory_limit: std::sync::atomic::AtomicU64,
    /// Bytes its live buffers hold.
    pub memory_in_use: std::sync::atomic::AtomicU64,
    /// Every pipeline is created through this cache, loaded from disk at
    /// creation and written back at drop when a pipeline was added
    /// (`pipeline_cache.rs`).
    pub pipeline_cache: vk::PipelineCache,
    disk_cache: Option<pipeline_cache::DiskCache>,
    pub pipelines_created: std::sync::atomic::AtomicBool,
}

// The raw pointer is the messenger's user data, an `Arc` we keep alive.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

/// A Vulkan device to record compute work on. Cheap to clone (shared handle).
#[derive(Clone)]
pub struct Context {
    pub(crate) shared: Arc<Shared>,
}

/// Handles of a host engine's Vulkan objects that topocast borrows: it never
/// destroys them. The host must keep them alive longer than the [`Context`].
pub struct RawHandles {
    /// The host's instance, which created `physical_device`.
    pub instance: ash::Instance,
    /// The adapter `device` was created on.
    pub physical_device: vk::PhysicalDevice,
    /// The host's logical device; it must meet this module's requirements.
    pub device: ash::Device,
    /// A queue with compute support that topocast submits its work to.
    pub queue: vk::Queue,
    /// Family index of `queue`.
    pub queue_family: u32,
    /// Set when the host enabled `VK_EXT_debug_utils`; topocast then names its objects.
    pub debug_utils: bool,
}

/// Validation messages reported by every context of this process (the
/// command line exits with an error when any was).
static VALIDATION_MESSAGES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many validation messages this process's contexts have reported.
pub fn validation_message_count() -> usize {
    VALIDATION_MESSAGES.load(std::sync::atomic::Ordering::Relaxed)
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if data.is_null() || user.is_null() {
        return vk::FALSE;
    }
    let message = unsafe { (*data).message_as_c_str() }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    let level = if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        "error"
    } else {
        "warning"
    };
    eprintln!("[vulkan validation {level}] {message}");
    VALIDATION_MESSAGES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let sink = unsafe { &*(user as *const Mutex<Vec<String>>) };
    if let Ok(mut sink) = sink.lock() {
        sink.push(format!("{level}: {message}"));
    }
    vk::FALSE
}

fn device_type_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
        vk::PhysicalDeviceType::CPU => "CPU",
        _ => "other",
    }
}

fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}

fn query_info(instance: &ash::Instance, pd: vk::PhysicalDevice, queue_family: u32) -> DeviceInfo {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut size_control = vk::PhysicalDeviceSubgroupSizeControlProperties::default();
    let props = unsafe { instance.get_physical_device_properties(pd) };
    let has_size_control = props.api_version >= vk::API_VERSION_1_3
        || has_device_extension(instance, pd, ash::ext::subgroup_size_control::NAME);
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut subgroup)
        .push_next(&mut driver);
    if has_size_control {
        props2 = props2.push_next(&mut size_control);
    }
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let props = props2.properties;
    let limits = props.limits;
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let timestamps = families
        .get(queue_family as usize)
        .map(|f| f.timestamp_valid_bits > 0)
        .unwrap_or(false);
    let full_subgroups = has_size_control && subgroup_size_control_features(instance, pd).1;
    DeviceInfo {
        name: props
            .device_name_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        driver_name: driver
            .driver_name_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        driver_info: driver
            .driver_info_as_c_str()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        device_type: device_type_name(props.device_type).to_string(),
        api_version: version_string(props.api_version),
        vendor_id: props.vendor_id,
        subgroup_size: subgroup.subgroup_size,
        min_subgroup_size: if has_size_control {
            size_control.min_subgroup_size
        } else {
            subgroup.subgroup_size
        },
        max_subgroup_size: if has_size_control {
            size_control.max_subgroup_size
        } else {
            subgroup.subgroup_size
        },
        full_subgroups,
        max_shared_memory_bytes: limits.max_compute_shared_memory_size,
        max_workgroup_invocations: limits.max_compute_work_group_invocations,
        max_workgroup_count: limits.max_compute_work_group_count,
        // (A smaller limit may be set for testing what larger sets meet.)
        max_storage_buffer_range: std::env::var(BINDING_LIMIT_ENV)
            .ok()
            .and_then(|v| v.parse::<u32>().ok())
            .map_or(limits.max_storage_buffer_range, |v| {
                v.clamp(1 << 16, limits.max_storage_buffer_range)
            }),
        max_texel_buffer_elements: limits.max_texel_buffer_elements,
        max_push_constant_bytes: limits.max_push_constants_size,
        timestamp_period_ns: limits.timestamp_period,
        timestamps: timestamps && limits.timestamp_compute_and_graphics == vk::TRUE,
        pipeline_executable_properties: has_device_extension(
            instance,
            pd,
            ash::khr::pipeline_executable_properties::NAME,
        ),
        pipeline_statistics: false,
    }
}

/// Whether the device can capture pipeline statistics (the extension and its feature).
fn pipeline_executable_info_supported(instance: &ash::Instance, pd: vk::PhysicalDevice) -> bool {
    if !has_device_extension(instance, pd, ash::khr::pipeline_executable_properties::NAME) {
        return false;
    }
    let mut pe = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut pe);
    unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    pe.pipeline_executable_info == vk::TRUE
}

fn has_device_extension(instance: &ash::Instance, pd: vk::PhysicalDevice, name: &CStr) -> bool {
    unsafe { instance.enumerate_device_extension_properties(pd) }
        .map(|exts| {
            exts.iter().any(|e| {
                e.extension_name_as_c_str()
                    .map(|n| n == name)
                    .unwrap_or(false)
            })
        })
        .unwrap_or(false)
}

/// (subgroupSizeControl, computeFullSubgroups) as the device reports them.
fn subgroup_size_control_features(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
) -> (bool, bool) {
    let mut sc = vk::PhysicalDeviceSubgroupSizeControlFeatures::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut sc);
    unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    (
        sc.subgroup_size_control == vk::TRUE,
        sc.compute_full_subgroups == vk::TRUE,
    )
}

fn compute_queue_family(instance: &ash::Instance, pd: vk::PhysicalDevice) -> Option<u32> {
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    // Prefer a compute queue with timestamps; any compute queue otherwise.
    let compute = |f: &vk::QueueFamilyProperties| f.queue_flags.contains(vk::QueueFlags::COMPUTE);
    families
        .iter()
        .position(|f| compute(f) && f.timestamp_valid_bits > 0)
        .or_else(|| families.iter().position(compute))
        .map(|i| i as u32)
}

/// Checks what topocast needs of a device, naming the first thing missing.
fn check_requirements(
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
) -> std::result::Result<(), String> {
    let props = unsafe { instance.get_physical_device_properties(pd) };
    if props.api_version < vk::API_VERSION_1_2 {
        return Err(format!(
            "Vulkan 1.2 (it has {})",
            version_string(props.api_version)
        ));
    }
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup);
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let need = vk::SubgroupFeatureFlags::BASIC
        | vk::SubgroupFeatureFlags::VOTE
        | vk::SubgroupFeatureFlags::ARITHMETIC
        | vk::SubgroupFeatureFlags::BALLOT
        | vk::SubgroupFeatureFlags::SHUFFLE;
    if !subgroup
        .supported_stages
        .contains(vk::ShaderStageFlags::COMPUTE)
        || !subgroup.supported_operations.contains(need)
    {
        return Err(
            "subgroup operations (basic, vote, arithmetic, ballot, shuffle) in compute shaders"
                .into(),
        );
    }
    if !has_device_extension(instance, pd, ash::khr::push_descriptor::NAME) {
        return Err("the extension VK_KHR_push_descriptor".into());
    }
    if compute_queue_family(instance, pd).is_none() {
        return Err("a compute queue".into());
    }
    Ok(())
}

impl Context {
    /// Creates topocast's own instance and device, with validation as
    /// `TOPOCAST_VALIDATION` says and the adapter `TOPOCAST_ADAPTER` names.
    ///
    /// ```no_run
    /// let ctx = topocast::Context::new()?;
    /// println!("{}", ctx.info().name);
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn new() -> Result<Self> {
        Self::with_options(ContextOptions::default())
    }

    /// Creates topocast's own instance and device as `options` say: validation, the
    /// adapter (ranked discrete, integrated, virtual, other, CPU among those that
    /// qualify) and presentation support.
    pub fn with_options(options: ContextOptions) -> Result<Self> {
        let entry =
            unsafe { ash::Entry::load() }.map_err(|e| Error::LoaderMissing(e.to_string()))?;
        let env_validation = std::env::var(VALIDATION_ENV).unwrap_or_default();
        let layers_available =
            unsafe { entry.enumerate_instance_layer_properties() }.unwrap_or_default();
        let layer_installed = layers_available.iter().any(|l| {
            l.layer_name_as_c_str()
                .map(|n| n == VALIDATION_LAYER)
                .unwrap_or(false)
        });
        let (want_validation, want_sync) = match options.validation {
            Validation::Off => (false, false),
            Validation::IfAvailable => (layer_installed, false),
            Validation::SyncIfAvailable => (layer_installed, true),
            Validation::FromEnvironment => match env_validation.as_str() {
                "" | "0" | "off" => (false, false),
                "sync" => (true, true),
                _ => (true, false),
            },
        };
        if want_validation && !layer_installed {
            return Err(Error::Unsupported(format!(
                "{VALIDATION_ENV} is set but VK_LAYER_KHRONOS_validation is not installed: apt-get install vulkan-validationlayers"
            )));
        }
        let instance_exts =
            unsafe { entry.enumerate_instance_extension_properties(None) }.unwrap_or_default();
        let has_debug_utils = instance_exts.iter().any(|e| {
            e.extension_name_as_c_str()
                .map(|n| n == ash::ext::debug_utils::NAME)
                .unwrap_or(false)
        });

        let app_name = c"topocast";
        let app = vk::ApplicationInfo::default()
            .application_name(app_name)
            .engine_name(app_name)
            .api_version(vk::API_VERSION_1_3);
        let layer_ptrs: Vec<*const i8> = if want_validation {
            vec![VALIDATION_LAYER.as_ptr()]
        } else {
            vec![]
        };
        let mut ext_ptrs: Vec<*const i8> = Vec::new();
        if has_debug_utils {
            ext_ptrs.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        if want_validation {
            ext_ptrs.push(ash::ext::validation_features::NAME.as_ptr());
        }
        if options.presentation {
            for name in [
                ash::khr::surface::NAME,
                ash::khr::xlib_surface::NAME,
                ash::khr::xcb_surface::NAME,
            ] {
                if instance_exts.iter().any(|e| {
                    e.extension_name_as_c_str()
                        .map(|n| n == name)
                        .unwrap_or(false)
                }) {
                    ext_ptrs.push(name.as_ptr());
                }
            }
        }
        let sync_enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut validation_features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&sync_enables);
        let mut instance_info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layer_ptrs)
            .enabled_extension_names(&ext_ptrs);
        if want_sync {
            instance_info = instance_info.push_next(&mut validation_features);
        }
        let instance =
            unsafe { entry.create_instance(&instance_info, None) }.map_err(|e| match e {
                vk::Result::ERROR_INCOMPATIBLE_DRIVER => {
                    Error::NoDevice("the Vulkan loader found no driver".into())
                }
                other => Error::vk("vkCreateInstance", other),
            })?;

        let mut messenger = None;
        if has_debug_utils && want_validation {
            let sink: Arc<Mutex<Vec<String>>> = Arc::new(Mutex::new(Vec::new()));
            let user = Arc::into_raw(sink);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                        | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE
                        | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
                )
                .pfn_user_callback(Some(debug_callback))
                .user_data(user as *mut c_void);
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            match unsafe { loader.create_debug_utils_messenger(&info, None) } {
                Ok(m) => messenger = Some((loader, m, user)),
                Err(e) => {
                    unsafe {
                        drop(Arc::from_raw(user));
                        instance.destroy_instance(None);
                    }
                    return Err(Error::vk("vkCreateDebugUtilsMessengerEXT", e));
                }
            }
        }

        let destroy_instance = |messenger: &Option<(
            ash::ext::debug_utils::Instance,
            vk::DebugUtilsMessengerEXT,
            *const Mutex<Vec<String>>,
        )>| unsafe {
            if let Some((loader, m, user)) = messenger {
                loader.destroy_debug_utils_messenger(*m, None);
                drop(Arc::from_raw(*user));
            }
            instance.destroy_instance(None);
        };

        let pick = (|| -> Result<(vk::PhysicalDevice, u32)> {
            let devices = unsafe { instance.enumerate_physical_devices() }
                .vk("vkEnumeratePhysicalDevices")?;
            if devices.is_empty() {
                return Err(Error::NoDevice(
                    "the Vulkan loader reports no physical device".into(),
                ));
            }
            let wanted = options
                .adapter
                .clone()
                .or_else(|| std::env::var(ADAPTER_ENV).ok())
                .filter(|s| !s.is_empty());
            let mut candidates = Vec::new();
            let mut rejected = Vec::new();
            for pd in devices {
                let props = unsafe { instance.get_physical_device_properties(pd) };
                let name = props
                    .device_name_as_c_str()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                if let Some(w) = &wanted {
                    if !name.to_lowercase().contains(&w.to_lowercase()) {
                        rejected.push(format!("{name} (not named by {ADAPTER_ENV}={w})"));
                        continue;
                    }
                }
                match check_requirements(&instance, pd) {
                    Ok(()) => {
                        let rank = match props.device_type {
                            vk::PhysicalDeviceType::DISCRETE_GPU => 0,
                            vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
                            vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
                            vk::PhysicalDeviceType::CPU => 4,
                            _ => 3,
                        };
                        candidates.push((rank, pd));
                    }
                    Err(missing) => rejected.push(format!("{name} (lacks {missing})")),
                }
            }
            candidates.sort_by_key(|(rank, _)| *rank);
            if let (Some(n), Some(&(best, _))) = (options.nth, candidates.first()) {
                let kind = candidates.iter().filter(|(r, _)| *r == best).count();
                candidates.rotate_left(n % kind);
            }
            let Some((_, pd)) = candidates.first().copied() else {
                return Err(Error::NoDevice(format!(
                    "no adapter qualifies: {}",
                    rejected.join("; ")
                )));
            };
            let family = compute_queue_family(&instance, pd)
                .ok_or_else(|| Error::NoDevice("no compute queue".into()))?;
            Ok((pd, family))
        })();
        let (physical_device, queue_family) = match pick {
            Ok(v) => v,
            Err(e) => {
                destroy_instance(&messenger);
                return Err(e);
            }
        };

        let props = unsafe { instance.get_physical_device_properties(physical_device) };
        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        let mut device_exts = vec![ash::khr::push_descriptor::NAME.as_ptr()];
        if options.presentation {
            if !has_device_extension(&instance, physical_device, ash::khr::swapchain::NAME) {
                destroy_instance(&messenger);
                return Err(Error::Unsupported(
                    "the adapter cannot present (no VK_KHR_swapchain)".into(),
                ));
            }
            device_exts.push(ash::khr::swapchain::NAME.as_ptr());
        }
        let has_size_control_ext = has_device_extension(
            &instance,
            physical_device,
            ash::ext::subgroup_size_control::NAME,
        );
        let core13 = props.api_version >= vk::API_VERSION_1_3;
        if !core13 && has_size_control_ext {
            device_exts.push(ash::ext::subgroup_size_control::NAME.as_ptr());
        }
        let (size_control, full_subgroups) = if core13 || has_size_control_ext {
            subgroup_size_control_features(&instance, physical_device)
        } else {
            (false, false)
        };
        let mut sc_features = vk::PhysicalDeviceSubgroupSizeControlFeatures::default()
            .subgroup_size_control(size_control)
            .compute_full_subgroups(full_subgroups);
        // Registers per pipeline for `topocast occupancy`, where the driver can report them.
        let statistics = pipeline_executable_info_supported(&instance, physical_device);
        if statistics {
            device_exts.push(ash::khr::pipeline_executable_properties::NAME.as_ptr());
        }
        let mut pe_features = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default()
            .pipeline_executable_info(true);
        let mut device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_extension_names(&device_exts);
        if size_control || full_subgroups {
            device_info = device_info.push_next(&mut sc_features);
        }
        if statistics {
            device_info = device_info.push_next(&mut pe_features);
        }
        let device = match unsafe { instance.create_device(physical_device, &device_info, None) } {
            Ok(d) => d,
            Err(e) => {
                destroy_instance(&messenger);
                return Err(Error::vk("vkCreateDevice", e));
            }
        };
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let mut info = query_info(&instance, physical_device, queue_family);
        info.pipeline_statistics = statistics;
        Self::finish(
            Some(entry),
            instance,
            physical_device,
            device,
            queue,
            queue_family,
            has_debug_utils,
            messenger,
            true,
            info,
        )
    }

    /// Wraps a host engine's instance, device and queue without taking
    /// ownership: dropping the `Context` destroys only what topocast created
    /// (its allocator's memory, command pool, pipelines, buffers). The device
    /// must meet the requirements listed in this module's documentation.
    ///
    /// ```no_run
    /// # fn engine() -> (ash::Instance, ash::vk::PhysicalDevice, ash::Device, ash::vk::Queue, u32) { unimplemented!() }
    /// let (instance, physical_device, device, queue, queue_family) = engine();
    /// let ctx = topocast::Context::from_raw(topocast::gpu::RawHandles {
    ///     instance,
    ///     physical_device,
    ///     device,
    ///     queue,
    ///     queue_family,
    ///     debug_utils: false,
    /// })?;
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn from_raw(handles: RawHandles) -> Result<Self> {
        check_requirements(&handles.instance, handles.physical_device)
            .map_err(Error::MissingFeature)?;
        let info = query_info(
            &handles.instance,
            handles.physical_device,
            handles.queue_family,
        );
        Self::finish(
            None,
            handles.instance,
            handles.physical_device,
            handles.device,
            handles.queue,
            handles.queue_family,
            handles.debug_utils,
            None,
            false,
            info,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        entry: Option<ash::Entry>,
        instance: ash::Instance,
        physical_device: vk::PhysicalDevice,
        device: ash::Device,
        queue: vk::Queue,
        queue_family: u32,
        debug_utils: bool,
        messenger: Option<(
            ash::ext::debug_utils::Instance,
            vk::DebugUtilsMessengerEXT,
            *const Mutex<Vec<String>>,
        )>,
        owns_device: bool,
        info: DeviceInfo,
    ) -> Result<Self> {
        let cleanup = |device: &ash::Device| unsafe {
            if owns_device {
                device.destroy_device(None);
                if let Some((loader, m, user)) = &messenger {
                    loader.destroy_debug_utils_messenger(*m, None);
                    drop(Arc::from_raw(*user));
                }
                instance.destroy_instance(None);
            }
        };
        let allocator = match Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        }) {
            Ok(a) => a,
            Err(e) => {
                cleanup(&device);
                return Err(Error::Allocation {
                    what: "allocator".into(),
                    message: e.to_string(),
                });
            }
        };
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(queue_family)
            .flags(
                vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER
                    | vk::CommandPoolCreateFlags::TRANSIENT,
            );
        let command_pool = match unsafe { device.create_command_pool(&pool_info, None) } {
            Ok(p) => p,
            Err(e) => {
                drop(allocator);
                cleanup(&device);
                return Err(Error::vk("vkCreateCommandPool", e));
            }
        };
        let push_descriptor = ash::khr::push_descriptor::Device::new(&instance, &device);
        // The largest device-local heap: topocast's allocations together stay
        // within it (lavapipe's "device memory" is the host's, where going
        // past it would swap rather than fail).
        let device_local_bytes = {
            let props = unsafe { instance.get_physical_device_memory_properties(physical_device) };
            props.memory_heaps[..props.memory_heap_count as usize]
                .iter()
                .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
                .map(|h| h.size)
                .max()
                .unwrap_or(u64::MAX)
        };
        let debug_names =
            debug_utils.then(|| ash::ext::debug_utils::Device::new(&instance, &device));
        let disk_cache = pipeline_cache::DiskCache::locate(unsafe {
            instance.get_physical_device_properties(physical_device)
        });
        let initial = disk_cache.as_ref().map(|c| c.load()).unwrap_or_default();
        let create_cache = |data: &[u8]| unsafe {
            device.create_pipeline_cache(
                &vk::PipelineCacheCreateInfo::default().initial_data(data),
                None,
            )
        };
        // A driver that rejects the cached data gets an empty cache.
        let pipeline_cache = match create_cache(&initial).or_else(|_| create_cache(&[])) {
            Ok(c) => c,
            Err(e) => {
                unsafe { device.destroy_command_pool(command_pool, None) };
                drop(allocator);
                cleanup(&device);
                return Err(Error::vk("vkCreatePipelineCache", e));
            }
        };
        let ctx = Context {
            shared: Arc::new(Shared {
                _entry: entry,
                instance,
                physical_device,
                device,
                queue,
                queue_family,
                allocator: ManuallyDrop::new(Mutex::new(allocator)),
                push_descriptor,
                debug_names,
                messenger,
                command_pool: Mutex::new(command_pool),
                owns_device,
                info,
                memory_limit: std::sync::atomic::AtomicU64::new(device_local_bytes),
                memory_in_use: std::sync::atomic::AtomicU64::new(0),
                pipeline_cache,
                disk_cache,
                pipelines_created: std::sync::atomic::AtomicBool::new(false),
            }),
        };
        ctx.name_object(command_pool, "topocast one-shot command pool");
        ctx.name_object(pipeline_cache, "topocast pipeline cache");
        if owns_device {
            ctx.name_object(ctx.shared.device.handle(), "topocast device");
            ctx.name_object(ctx.shared.queue, "topocast compute queue");
        }
        Ok(ctx)
    }

    /// What the device is and its limits, queried once at creation.
    pub fn info(&self) -> &DeviceInfo {
        &self.shared.info
    }

    /// Caps what topocast allocates on this device (default: its largest
    /// device-local heap). A host embedding topocast gives it a budget; an
    /// allocation past it fails with [`Error::OutOfMemory`] before Vulkan is asked.
    pub fn set_memory_limit(&self, bytes: u64) {
        self.shared
            .memory_limit
            .store(bytes, std::sync::atomic::Ordering::Relaxed);
    }

    /// Bytes topocast's live buffers hold on this device.
    pub fn memory_in_use(&self) -> u64 {
        self.shared
            .memory_in_use
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The Vulkan entry points (None for a context over a host's handles).
    pub fn entry(&self) -> Option<&ash::Entry> {
        self.shared._entry.as_ref()
    }

    /// The Vulkan instance (topocast's own or the host's).
    pub fn instance(&self) -> &ash::Instance {
        &self.shared.instance
    }

    /// The adapter the device runs on.
    pub fn physical_device(&self) -> vk::PhysicalDevice {
        self.shared.physical_device
    }

    /// The compute queue topocast submits to.
    pub fn queue(&self) -> vk::Queue {
        self.shared.queue
    }

    /// Family index of [`Context::queue`].
    pub fn queue_family(&self) -> u32 {
        self.shared.queue_family
    }

    /// The logical device, for recording commands and creating objects.
    pub fn device(&self) -> &ash::Device {
        &self.shared.device
    }

    /// Validation messages (warnings and errors) received so far. Always empty
    /// when validation is off or the device is borrowed.
    pub fn validation_messages(&self) -> Vec<String> {
        match &self.shared.messenger {
            Some((_, _, user)) => unsafe { &**user }
                .lock()
                .map(|m| m.clone())
                .unwrap_or_default(),
            None => Vec::new(),
        }
    }

    /// Whether this context receives validation messages (a messenger is installed).
    pub fn validation_enabled(&self) -> bool {
        self.shared.messenger.is_some()
    }

    /// Gives a Vulkan object a debug name (a no-op without `VK_EXT_debug_utils`).
    pub fn name_object<H: vk::Handle>(&self, handle: H, name: &str) {
        if let Some(du) = &self.shared.debug_names {
            let Ok(cname) = CString::new(name.replace('\0', " ")) else {
                return;
            };
            let info = vk::DebugUtilsObjectNameInfoEXT::default()
                .object_handle(handle)
                .object_name(&cname);
            let _ = unsafe { du.set_debug_utils_object_name(&info) };
        }
    }

    /// Records with `record` into a fresh command buffer, submits it to the
    /// queue and waits for it to finish.
    pub fn submit_and_wait<R>(
        &self,
        label: &str,
        record: impl FnOnce(vk::CommandBuffer) -> Result<R>,
    ) -> Result<R> {
        let device = &self.shared.device;
        let pool = self
            .shared
            .command_pool
            .lock()
            .map_err(|_| Error::Unsupported("command pool lock poisoned".into()))?;
        let cmd = unsafe {
            device.allocate_command_buffers(
                &vk::CommandBufferAllocateInfo::default()
                    .command_pool(*pool)
                    .level(vk::CommandBufferLevel::PRIMARY)
                    .command_buffer_count(1),
            )
        }
        .vk("vkAllocateCommandBuffers")?[0];
        self.name_object(cmd, label);
        let fence = match unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) } {
            Ok(f) => f,
            Err(e) => {
                unsafe { device.free_command_buffers(*pool, &[cmd]) };
                return Err(Error::vk("vkCreateFence", e));
            }
        };
        self.name_object(fence, label);
        let result = (|| {
            unsafe {
                device
                    .begin_command_buffer(
                        cmd,
                        &vk::CommandBufferBeginInfo::default()
                            .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
                    )
                    .vk("vkBeginCommandBuffer")?
            };
            let value = record(cmd)?;
            unsafe { device.end_command_buffer(cmd).vk("vkEndCommandBuffer")? };
            let cmds = [cmd];
            let submit = vk::SubmitInfo::default().command_buffers(&cmds);
            unsafe {
                device
                    .queue_submit(self.shared.queue, &[submit], fence)
                    .vk("vkQueueSubmit")?;
                device
                    .wait_for_fences(&[fence], true, u64::MAX)
                    .map_err(|e| match e {
                        vk::Result::ERROR_DEVICE_LOST => Error::DeviceLost(label.to_string()),
                        other => Error::vk("vkWaitForFences", other),
                    })?;
            }
            Ok(value)
        })();
        unsafe {
            device.destroy_fence(fence, None);
            device.free_command_buffers(*pool, &[cmd]);
        }
        result
    }

    /// A barrier that makes compute-shader and transfer writes visible to
    /// later compute-shader and transfer reads and writes.
    pub fn compute_barrier(&self, cmd: vk::CommandBuffer) {
        let barrier = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE
                    | vk::AccessFlags::INDIRECT_COMMAND_READ,
            );
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        unsafe {
            self.shared.device.cmd_pipeline_barrier(
                cmd,
                stages,
                stages | vk::PipelineStageFlags::DRAW_INDIRECT,
                vk::DependencyFlags::empty(),
                &[barrier],
                &[],
                &[],
            )
        };
    }

    /// Waits until the device has finished all submitted work (`vkDeviceWaitIdle`).
    pub fn wait_idle(&self) -> Result<()> {
        unsafe { self.shared.device.device_wait_idle() }.vk("vkDeviceWaitIdle")
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            if let Ok(pool) = self.command_pool.lock() {
                self.device.destroy_command_pool(*pool, None);
            }
            if let Some(disk) = &self.disk_cache {
                if self
                    .pipelines_created
                    .load(std::sync::atomic::Ordering::Relaxed)
                {
                    if let Ok(data) = self.device.get_pipeline_cache_data(self.pipeline_cache) {
                        disk.store(&data);
                    }
                }
            }
            self.device
                .destroy_pipeline_cache(self.pipeline_cache, None);
            // The allocator frees its memory blocks; it must go before the device.
            ManuallyDrop::drop(&mut self.allocator);
            if self.owns_device {
                self.device.destroy_device(None);
                if let Some((loader, m, user)) = self.messenger.take() {
                    loader.destroy_debug_utils_messenger(m, None);
                    drop(Arc::from_raw(user));
                }
                self.instance.destroy_instance(None);
            }
        }
    }
}
