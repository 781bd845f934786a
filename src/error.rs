//! The one error type of the public API. Messages say what went wrong and,
//! where the user can act, what to do.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("no Vulkan loader found ({0}). Install one: apt-get install libvulkan1 mesa-vulkan-drivers (lavapipe runs Vulkan on the CPU)")]
    LoaderMissing(String),
    #[error("no usable Vulkan device: {0}. On a machine without a GPU install lavapipe: apt-get install mesa-vulkan-drivers")]
    NoDevice(String),
    #[error("the Vulkan device lacks {0}, which topocast needs")]
    MissingFeature(String),
    #[error("GPU out of memory while allocating {what} ({bytes} bytes); try a smaller image or particle set")]
    OutOfMemory { what: String, bytes: u64 },
    #[error("the Vulkan device was lost during {0}")]
    DeviceLost(String),
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan {
        call: &'static str,
        result: ash::vk::Result,
    },
    #[error("GPU allocation of {what} failed: {message}")]
    Allocation { what: String, message: String },
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: at byte {offset}: {message}")]
    Binary {
        path: PathBuf,
        offset: u64,
        message: String,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid input: {0}")]
    Invalid(String),
    #[error("{0}")]
    Unsupported(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Maps a `VkResult` from `call`: out-of-memory and device loss get their own
    /// variants because a user can act on them; everything else is unexpected.
    pub fn vk(call: &'static str, result: ash::vk::Result) -> Self {
        use ash::vk::Result as R;
        match result {
            R::ERROR_OUT_OF_DEVICE_MEMORY | R::ERROR_OUT_OF_HOST_MEMORY => Error::OutOfMemory {
                what: call.to_string(),
                bytes: 0,
            },
            R::ERROR_DEVICE_LOST => Error::DeviceLost(call.to_string()),
            _ => Error::Vulkan { call, result },
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// `result.vk("vkFoo")?` turns an `ash` result into an [`Error`].
pub trait VkResultExt<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, ash::vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|r| Error::vk(call, r))
    }
}
