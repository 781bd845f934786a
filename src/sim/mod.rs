//! The GPU SPH solver and the built-in scenes it runs.

pub mod scenes;
pub mod sph;
