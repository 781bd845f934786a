//! A `VkPipelineCache` kept on disk between runs, so that a command's
//! pipelines compile once per device, driver and build of the shaders.
//!
//! The file lives in `$TOPOCAST_CACHE_DIR`, else `$XDG_CACHE_HOME/topocast`,
//! else `~/.cache/topocast`; `TOPOCAST_PIPELINE_CACHE=off` turns it off. Its
//! name carries the device's vendor and device ids, the driver version, the
//! driver's pipeline-cache UUID and a hash of every shader's SPIR-V, so a new
//! driver or a new build of topocast starts from an empty cache (and removes
//! the files of this device's earlier builds). The file holds a magic word, a
//! hash of the data and the data; a file that fails either check, or whose
//! Vulkan header names another device, is ignored and rewritten. It is
//! written atomically (a temporary file, then a rename) when the context is
//! dropped, only if a pipeline was created.

use ash::vk;
use std::path::PathBuf;

const MAGIC: &[u8; 8] = b"TPCCACHE";

/// FNV-1a, 64 bits: enough to notice a torn or stale file.
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Hash of every shader the build compiled.
fn shaders_hash() -> u64 {
    fnv1a(
        crate::gpu::shaders::SHADERS
            .iter()
            .flat_map(|s| s.name.bytes().chain(s.spirv.iter().copied())),
    )
}

fn cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("TOPOCAST_CACHE_DIR") {
        return Some(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d).join("topocast"));
    }
    std::env::var_os("HOME")
        .filter(|d| !d.is_empty())
        .map(|h| PathBuf::from(h).join(".cache").join("topocast"))
}

pub(crate) struct DiskCache {
    path: PathBuf,
    props: vk::PhysicalDeviceProperties,
}

impl DiskCache {
    /// Where this device's cache lives (None: turned off, or no cache folder).
    pub(crate) fn locate(props: vk::PhysicalDeviceProperties) -> Option<Self> {
        if matches!(
            std::env::var("TOPOCAST_PIPELINE_CACHE").as_deref(),
            Ok("off") | Ok("0")
        ) {
            return None;
        }
        let uuid: String = props
            .pipeline_cache_uuid
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let name = format!(
            "pipelines-{:04x}-{:04x}-{:08x}-{uuid}-{:016x}.bin",
            props.vendor_id,
            props.device_id,
            props.driver_version,
            shaders_hash()
        );
        Some(DiskCache {
            path: cache_dir()?.join(name),
            props,
        })
    }

    /// The cached data, if the file is whole and made for this device.
    pub(crate) fn load(&self) -> Vec<u8> {
        let Ok(bytes) = std::fs::read(&self.path) else {
            return Vec::new();
        };
        let valid = bytes.len() >= 16 + 32
            && &bytes[..8] == MAGIC
            && u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"))
                == fnv1a(bytes[16..].iter().copied());
        let data = if valid { &bytes[16..] } else { &[][..] };
        // Vulkan's own header: length, version one, vendor, device, UUID.
        let word = |i: usize| u32::from_le_bytes(data[4 * i..4 * i + 4].try_into().expect("4"));
        let matches = data.len() >= 32
            && word(0) as usize >= 32
            && word(1) == vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32
            && word(2) == self.props.vendor_id
            && word(3) == self.props.device_id
            && data[16..32] == self.props.pipeline_cache_uuid;
        if matches {
            data.to_vec()
        } else {
            let _ = std::fs::remove_file(&self.path);
            Vec::new()
        }
    }

    /// Writes `data` atomically and removes this device's caches of other builds.
    pub(crate) fn store(&self, data: &[u8]) {
        let Some(dir) = self.path.parent() else {
            return;
        };
        if std::fs::create_dir_all(dir).is_err() {
            return;
        }
        let mut bytes = Vec::with_capacity(16 + data.len());
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&fnv1a(data.iter().copied()).to_le_bytes());
        bytes.extend_from_slice(data);
        let tmp = self
            .path
            .with_extension(format!("tmp{}", std::process::id()));
        if std::fs::write(&tmp, &bytes).is_err() || std::fs::rename(&tmp, &self.path).is_err() {
            let _ = std::fs::remove_file(&tmp);
            return;
        }
        // Earlier builds' caches of this same device and driver.
        let name = self
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let prefix = name.rsplit_once('-').map(|(p, _)| p.to_string());
        if let (Some(prefix), Ok(entries)) = (prefix, std::fs::read_dir(dir)) {
            for e in entries.flatten() {
                let other = e.file_name().to_string_lossy().into_owned();
                if other != name && other.starts_with(&prefix) && other.ends_with(".bin") {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}
