//! topocast: volume raycasting of dynamic SPH particle sets on the GPU through
//! raw Vulkan, after Orthmann, Keller and Kolb, *Topology-Caching for Dynamic
//! Particle Volume Raycasting*. See ARCHITECTURE.md for the pipeline.
//!
//! The modules are layers, each importing only the ones above it in this
//! list: [`error`], [`gpu`], [`data`], [`octree`], [`render`], [`embed`],
//! then `sim` (feature `sim`) and `app` (feature `cli`, the commands).
//!
//! ```no_run
//! use topocast::render::tc::{TcRenderer, TcSwitches};
//! use topocast::{Context, ParticleSet, RenderSettings, TransferFunction};
//!
//! # fn main() -> topocast::Result<()> {
//! let ctx = Context::new()?; // or Context::from_raw with an engine's handles
//! let set = ParticleSet::load(std::path::Path::new("particles.csv"))?;
//! let field = set.field("density").expect("a density column").to_vec();
//! let transfer = TransferFunction::preset("coolwarm", ParticleSet::field_range(&field))?;
//! let settings =
//!     RenderSettings::for_particles(&set, set.three_quarter_view(), transfer, 800, 600);
//! let (image, report) =
//!     TcRenderer::new(&ctx)?.render(&ctx, &set, &field, &settings, &TcSwitches::default())?;
//! // The f64 CPU ground truth of the same view, and the difference.
//! let (truth, _) = topocast::render::reference::render(&set, &field, &settings)?;
//! let error = topocast::render::metrics::compare(&image, &truth)?;
//! println!("{:?} ms, rmse {:.2e}", report.timings_ms, error.rmse);
//! image.save_npy(std::path::Path::new("frame.npy"))?;
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]
// `!(x > 0.0)` and its kind are the checks that also reject NaN, on purpose
// wherever they stand; `partial_cmp` would hide that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod data;
pub mod embed;
pub mod error;
pub mod gpu;
pub mod octree;
pub mod render;

#[cfg(feature = "sim")]
#[allow(missing_docs)]
pub mod sim;

#[cfg(feature = "cli")]
#[allow(missing_docs)]
pub mod app;

pub use data::camera::Camera;
pub use data::field::{Interpolant, Kernel};
pub use data::particles::ParticleSet;
pub use data::transfer::TransferFunction;
pub use error::{Error, Result};
pub use gpu::Context;
pub use render::{Image, Method, RenderSettings};
