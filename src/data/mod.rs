//! The particle sets and what describes how they are seen: file formats,
//! kernels and interpolants, cameras and transfer functions.

pub mod camera;
pub mod field;
pub mod formats;
pub mod npy;
pub mod particles;
pub mod transfer;
