//! Named GPU buffers allocated through gpu-allocator, freed on drop.

use super::{Context, Shared};
use crate::error::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use std::sync::Arc;

pub use gpu_allocator::MemoryLocation;

/// A buffer and its memory. Dropping it frees both; the caller makes sure the
/// GPU no longer uses it (every topocast submission waits for its fence).
pub struct Buffer {
    pub(crate) raw: vk::Buffer,
    allocation: Option<Allocation>,
    /// False for a host's buffer wrapped by [`Context::wrap_buffer`]: never destroyed here.
    owned: bool,
    size: u64,
    name: String,
    shared: Arc<Shared>,
    /// The format its elements have when a shader reads it as a uniform texel
    /// buffer (`samplerBuffer`), and the view for that.
    texel: Option<(vk::Format, vk::BufferView)>,
}

impl Buffer {
    /// Declares the format of this buffer's elements and makes its view, so
    /// that shaders may read it as a uniform texel buffer (`samplerBuffer`,
    /// `usamplerBuffer`): a texel fetch is one vector gather where a
    /// storage-buffer load is one access per invocation (lavapipe), and it
    /// reads through the texture path on GPUs. Fails where the buffer holds
    /// more texels than the device's `maxTexelBufferElements`.
    pub fn with_texel_format(self, format: vk::Format) -> Result<Self> {
        let texel_bytes = match format {
            vk::Format::R32G32B32A32_SFLOAT
            | vk::Format::R32G32B32A32_UINT
            | vk::Format::R32G32B32A32_SINT => 16,
            vk::Format::R32G32_SFLOAT | vk::Format::R32G32_UINT => 8,
            _ => 4,
        };
        let texels = self.size / texel_bytes;
        let limit = self.shared.info.max_texel_buffer_elements as u64;
        if texels > limit {
            return Err(Error::Unsupported(format!(
                "buffer '{}' holds {texels} elements; {} reads at most {limit} per texel buffer",
                self.name, self.shared.info.name
            )));
        }
        let view = unsafe {
            self.shared.device.create_buffer_view(
                &vk::BufferViewCreateInfo::default()
                    .buffer(self.raw)
                    .format(format)
                    .offset(0)
                    .range(texels * texel_bytes),
                None,
            )
        }
        .map_err(|e| Error::vk("vkCreateBufferView", e))?;
        let mut this = self;
        this.texel = Some((format, view));
        Ok(this)
    }

    /// The texel format set by [`Buffer::with_texel_format`]; `None` until then.
    pub fn texel_format(&self) -> Option<vk::Format> {
        self.texel.map(|(f, _)| f)
    }

    pub(crate) fn texel_view(&self) -> Option<vk::BufferView> {
        self.texel.map(|(_, v)| v)
    }

    /// The Vulkan handle, for recording commands on it.
    pub fn raw(&self) -> vk::Buffer {
        self.raw
    }

    /// Size in bytes: the request rounded up to a multiple of 16 (at least 16), or
    /// the size a wrapped host buffer was given.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// The debug name it was created with (also its Vulkan object name).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The host-visible bytes of a `CpuToGpu` or `GpuToCpu` buffer.
    pub fn mapped(&self) -> Option<&[u8]> {
        self.allocation
            .as_ref()?
            .mapped_slice()
            .map(|s| &s[..self.size as usize])
    }

    /// The host-visible bytes of a `CpuToGpu` or `GpuToCpu` buffer, writable;
    /// `None` for device-only and wrapped buffers.
    pub fn mapped_mut(&mut self) -> Option<&mut [u8]> {
        let size = self.size as usize;
        self.allocation
            .as_mut()?
            .mapped_slice_mut()
            .map(|s| &mut s[..size])
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        if let Some((_, view)) = self.texel.take() {
            unsafe { self.shared.device.destroy_buffer_view(view, None) };
        }
        if let Some(allocation) = self.allocation.take() {
            self.shared
                .memory_in_use
                .fetch_sub(self.size, std::sync::atomic::Ordering::Relaxed);
            if let Ok(mut allocator) = self.shared.allocator.lock() {
                let _ = allocator.free(allocation);
            }
        }
        if self.owned {
            unsafe { self.shared.device.destroy_buffer(self.raw, None) };
        }
    }
}

const STORAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::from_raw(
    vk::BufferUsageFlags::STORAGE_BUFFER.as_raw()
        | vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER.as_raw()
        | vk::BufferUsageFlags::TRANSFER_SRC.as_raw()
        | vk::BufferUsageFlags::TRANSFER_DST.as_raw()
        | vk::BufferUsageFlags::INDIRECT_BUFFER.as_raw(),
);

impl Context {
    /// A buffer of at least `size` bytes (never zero: Vulkan forbids empty buffers).
    pub fn create_buffer(
        &self,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let size = size.max(16).next_multiple_of(16);
        use std::sync::atomic::Ordering::Relaxed;
        let limit = self.shared.memory_limit.load(Relaxed);
        let in_use = self.shared.memory_in_use.load(Relaxed);
        if in_use.saturating_add(size) > limit {
            return Err(Error::OutOfMemory {
                what: format!(
                    "{name} (with the {} MiB already held, past the device's {} MiB)",
                    in_use >> 20,
                    limit >> 20
                ),
                bytes: size,
            });
        }
        let device = &self.shared.device;
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = unsafe { device.create_buffer(&info, None) }.map_err(|e| match e {
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => {
                Error::OutOfMemory {
                    what: name.to_string(),
                    bytes: size,
                }
            }
            other => Error::vk("vkCreateBuffer", other),
        })?;
        let requirements = unsafe { device.get_buffer_memory_requirements(raw) };
        let allocation = self
            .shared
            .allocator
            .lock()
            .map_err(|_| Error::Unsupported("allocator lock poisoned".into()))?
            .allocate(&AllocationCreateDesc {
                name,
                requirements,
                location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            });
        let allocation = match allocation {
            Ok(a) => a,
            Err(e) => {
                unsafe { device.destroy_buffer(raw, None) };
                return Err(match e {
                    gpu_allocator::AllocationError::OutOfMemory => Error::OutOfMemory {
                        what: name.to_string(),
                        bytes: size,
                    },
                    other => Error::Allocation {
                        what: name.to_string(),
                        message: other.to_string(),
                    },
                });
            }
        };
        if let Err(e) =
            unsafe { device.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) }
        {
            let _ = self.shared.allocator.lock().map(|mut a| a.free(allocation));
            unsafe { device.destroy_buffer(raw, None) };
            return Err(Error::vk("vkBindBufferMemory", e));
        }
        self.name_object(raw, name);
        self.shared.memory_in_use.fetch_add(size, Relaxed);
        Ok(Buffer {
            raw,
            allocation: Some(allocation),
            owned: true,
            size,
            name: name.to_string(),
            shared: self.shared.clone(),
            texel: None,
        })
    }

    /// A host's buffer (created with at least `STORAGE_BUFFER` usage, and
    /// `UNIFORM_TEXEL_BUFFER` where topocast reads it as texels: the particles,
    /// [`Buffer::with_texel_format`]; `size` bytes, its memory bound) as a
    /// topocast [`Buffer`] that topocast binds but never frees: the host keeps
    /// it alive while topocast may use it.
    pub fn wrap_buffer(&self, raw: vk::Buffer, size: u64, name: &str) -> Buffer {
        Buffer {
            raw,
            allocation: None,
            owned: false,
            size,
            name: name.to_string(),
            shared: self.shared.clone(),
            texel: None,
        }
    }

    /// A device-local storage buffer (also a transfer source and destination).
    pub fn storage_buffer(&self, name: &str, size: u64) -> Result<Buffer> {
        // Shaders bind every storage buffer whole; a larger one than the device
        // can bind would be read out of range, not refused.
        let limit = self.info().max_storage_buffer_range as u64;
        if size > limit {
            return Err(Error::Unsupported(format!(
                "{name}: {size} bytes exceed the largest storage buffer this device binds ({limit} bytes); use a smaller image or fewer particles"
            )));
        }
        self.create_buffer(name, size, STORAGE, MemoryLocation::GpuOnly)
    }

    /// A device-local storage buffer filled with `data` through a staging copy.
    pub fn upload_buffer(&self, name: &str, data: &[u8]) -> Result<Buffer> {
        let buffer = self.storage_buffer(name, data.len() as u64)?;
        self.write_buffer(&buffer, 0, data)?;
        Ok(buffer)
    }

    /// Copies `data` into `buffer` at `offset` through a staging buffer and waits.
    pub fn write_buffer(&self, buffer: &Buffer, offset: u64, data: &[u8]) -> Result<()> {
        if data.is_empty() {
            return Ok(());
        }
        let mut staging = self.create_buffer(
            &format!("{} (staging)", buffer.name),
            data.len() as u64,
            vk::BufferUsageFlags::TRANSFER_SRC,
            MemoryLocation::CpuToGpu,
        )?;
        staging
            .mapped_mut()
            .ok_or_else(|| Error::Unsupported("staging buffer is not host visible".into()))?
            [..data.len()]
            .copy_from_slice(data);
        self.submit_and_wait("topocast upload", |cmd| {
            let region = vk::BufferCopy::default()
                .src_offset(0)
                .dst_offset(offset)
                .size(data.len() as u64);
            unsafe {
                self.shared
                    .device
                    .cmd_copy_buffer(cmd, staging.raw, buffer.raw, &[region])
            };
            Ok(())
        })
    }

    /// Reads `len` bytes of `buffer` from `offset` back to the host.
    pub fn read_buffer(&self, buffer: &Buffer, offset: u64, len: u64) -> Result<Vec<u8>> {
        if len == 0 {
            return Ok(Vec::new());
        }
        let staging = self.create_buffer(
            &format!("{} (readback)", buffer.name),
            len,
            vk::BufferUsageFlags::TRANSFER_DST,
            MemoryLocation::GpuToCpu,
        )?;
        self.submit_and_wait("topocast readback", |cmd| {
            let region = vk::BufferCopy::default()
                .src_offset(offset)
                .dst_offset(0)
                .size(len);
            unsafe {
                self.shared
                    .device
                    .cmd_copy_buffer(cmd, buffer.raw, staging.raw, &[region])
            };
            Ok(())
        })?;
        Ok(staging
            .mapped()
            .ok_or_else(|| Error::Unsupported("readback buffer is not host visible".into()))?
            [..len as usize]
            .to_vec())
    }

    /// Reads `count` values of `T` from the start of `buffer` (copied into an
    /// aligned vector, whatever the staging memory's alignment).
    pub fn read_pod<T: bytemuck::Pod>(&self, buffer: &Buffer, count: usize) -> Result<Vec<T>> {
        let bytes = self.read_buffer(buffer, 0, (count * std::mem::size_of::<T>()) as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Records a write of `values` at u32 index `index` (`vkCmdUpdateBuffer`).
    pub fn cmd_write_u32(
        &self,
        cmd: vk::CommandBuffer,
        buffer: &Buffer,
        index: u32,
        values: &[u32],
    ) {
        unsafe {
            self.shared.device.cmd_update_buffer(
                cmd,
                buffer.raw,
                index as u64 * 4,
                bytemuck::cast_slice(values),
            )
        };
    }

    /// Records a copy of the first `bytes` of `src` into `dst`.
    pub fn cmd_copy(&self, cmd: vk::CommandBuffer, src: &Buffer, dst: &Buffer, bytes: u64) {
        if bytes == 0 {
            return;
        }
        let region = vk::BufferCopy::default().size(bytes);
        unsafe {
            self.shared
                .device
                .cmd_copy_buffer(cmd, src.raw, dst.raw, &[region])
        };
    }

    /// Records a fill of the whole buffer with a 32-bit pattern.
    pub fn cmd_fill(&self, cmd: vk::CommandBuffer, buffer: &Buffer, value: u32) {
        unsafe {
            self.shared
                .device
                .cmd_fill_buffer(cmd, buffer.raw, 0, vk::WHOLE_SIZE, value)
        };
    }
}

/// Storage usage flags topocast needs on any buffer it binds (for hosts that
/// create the buffers themselves).
pub const STORAGE_USAGE: vk::BufferUsageFlags = STORAGE;
