//! The commands of the `topocast` binary (feature `cli`).

pub mod bench;
pub mod charts;
pub mod ranks;
pub mod resample;
pub mod simulate;
pub mod spread;
pub mod stability;
pub mod view;
