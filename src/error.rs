//! The one error type of the public API. Messages say what went wrong and,
//! where the user can act, what to do.

use std::path::PathBuf;

/// Everything that can go wrong in topocast: Vulkan setup and calls, GPU memory, and input files.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader library (`libvulkan`) could not be loaded by `ash::Entry::load`; holds
    /// its message.
    #[error("no Vulkan loader found ({0}). Install one: apt-get install libvulkan1 mesa-vulkan-drivers (lavapipe runs Vulkan on the CPU)")]
    LoaderMissing(String),
    /// No physical device offers what topocast needs (compute queue, Vulkan version); holds
    /// why.
    #[error("no usable Vulkan device: {0}. On a machine without a GPU install lavapipe: apt-get install mesa-vulkan-drivers")]
    NoDevice(String),
    /// The chosen device lacks a feature or extension topocast relies on; holds its name.
    #[error("the Vulkan device lacks {0}, which topocast needs")]
    MissingFeature(String),
    /// Device or host memory ran out, or a request exceeded the memory budget.
    #[error("GPU out of memory while allocating {what} ({bytes} bytes); try a smaller image or particle set")]
    OutOfMemory {
        /// The buffer or Vulkan call that needed the memory.
        what: String,
        /// Bytes requested; 0 when Vulkan reported the failure without a size.
        bytes: u64,
    },
    /// `VK_ERROR_DEVICE_LOST` (driver crash, GPU reset or hang); holds the call that saw it.
    #[error("the Vulkan device was lost during {0}")]
    DeviceLost(String),
    /// Any other failing Vulkan call, unexpected in normal use.
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan {
        /// Name of the Vulkan entry point, e.g. `vkCreateBuffer`.
        call: &'static str,
        /// The `VkResult` it returned.
        result: ash::vk::Result,
    },
    /// The GPU allocator failed for a reason other than running out of memory.
    #[error("GPU allocation of {what} failed: {message}")]
    Allocation {
        /// The buffer or image being allocated.
        what: String,
        /// The allocator's own message.
        message: String,
    },
    /// A text input file (CSV, ASCII VTK) is malformed at a known position.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file being read.
        path: PathBuf,
        /// 1-based line of the fault.
        line: usize,
        /// 1-based column (CSV field) of the fault; 0 when unknown.
        column: usize,
        /// What is wrong there.
        message: String,
    },
    /// A binary input file (binary VTK, raw records, gzip) is malformed or truncated.
    #[error("{path}: at byte {offset}: {message}")]
    Binary {
        /// The file being read.
        path: PathBuf,
        /// Byte offset of the fault in the (decompressed) data; 0 for whole-stream faults.
        offset: u64,
        /// What is wrong there.
        message: String,
    },
    /// Reading or writing a file failed at the OS level.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The caller's input or options are inconsistent or out of range; holds why.
    #[error("invalid input: {0}")]
    Invalid(String),
    /// A request this build, platform or device cannot serve (no window system, missing
    /// shader, unmapped buffer); the message is shown as is.
    #[error("{0}")]
    Unsupported(String),
}

/// `std::result::Result` with topocast's [`Error`].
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

    /// Wraps an I/O error together with the `path` it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// `result.vk("vkFoo")?` turns an `ash` result into an [`Error`].
pub trait VkResultExt<T> {
    /// Maps the error through [`Error::vk`], naming the Vulkan entry point `call`.
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, ash::vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|r| Error::vk(call, r))
    }
}
