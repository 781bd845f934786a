//! topocast: volume raycasting of dynamic SPH particle sets on the GPU through
//! raw Vulkan, after Orthmann, Keller and Kolb, *Topology-Caching for Dynamic
//! Particle Volume Raycasting*. See ARCHITECTURE.md for the pipeline.

pub mod bench;
pub mod bounds;
pub mod camera;
pub mod charts;
pub mod embed;
pub mod error;
pub mod field;
pub mod formats;
pub mod gpu;
pub mod gpu_types;
pub mod grid;
pub mod metrics;
pub mod npy;
pub mod occupancy;
pub mod octree;
pub mod particles;
pub mod reflect;
pub mod render;
pub mod scan;
pub mod scenes;
pub mod shaders;
pub mod simulate;
pub mod sort;
pub mod sph;
pub mod stability;
pub mod stats;
pub mod transfer;
pub mod view;

pub use camera::Camera;
pub use error::{Error, Result};
pub use field::{Interpolant, Kernel};
pub use gpu::Context;
pub use particles::ParticleSet;
pub use render::{Image, Method, RenderSettings};
pub use transfer::TransferFunction;
