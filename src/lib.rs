//! topocast: volume raycasting of dynamic SPH particle sets on the GPU through
//! raw Vulkan, after Orthmann, Keller and Kolb, *Topology-Caching for Dynamic
//! Particle Volume Raycasting*. See ARCHITECTURE.md for the pipeline.
//!
//! The modules are layers, each importing only the ones above it in this
//! list: [`error`], [`gpu`], [`data`], [`octree`], [`render`], [`embed`],
//! then `sim` (feature `sim`) and `app` (feature `cli`, the commands).

#![deny(missing_docs)]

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
