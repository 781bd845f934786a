//! The stats JSON every method writes (`--stats FILE.json`).

use crate::render::metrics::ImageError;
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Clone, Debug, Serialize)]
pub struct Timings {
    pub build: f64,
    pub cast: f64,
    pub total: f64,
    /// Every measured stage, by name.
    pub stages: BTreeMap<String, f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RenderStats {
    pub method: String,
    pub scene: String,
    pub particles: usize,
    pub width: u32,
    pub height: u32,
    pub device: String,
    pub driver: String,
    pub field: String,
    pub kernel: crate::Kernel,
    pub interpolant: crate::Interpolant,
    pub step: f32,
    pub mode: crate::render::RenderMode,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iso_value: Option<f32>,
    /// tc: rays each invocation of the cast carried.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_per_invocation: Option<u32>,
    /// Where the times come from: GPU timestamps or CPU wall clock.
    pub timing_source: String,
    pub timings_ms: Timings,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
    /// The GPU cast's work counters (tc and basic), summed over the frame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub work: Option<crate::render::Work>,
    /// tc: the share of samples taken at a coarser level or spacing
    /// (`work.coarse_samples / work.samples`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coarse_sample_share: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<ImageError>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compared_to: Option<String>,
}

/// Milliseconds of the stages named `name` in a (name, ms) list (0 if none).
pub fn stage_ms(stages: &[(String, f64)], name: &str) -> f64 {
    stages
        .iter()
        .filter(|(n, _)| n == name)
        .map(|(_, t)| t)
        .sum()
}

impl Timings {
    pub fn from_stages(stages: &[(String, f64)]) -> Self {
        let get = |name: &str| stage_ms(stages, name);
        let map: BTreeMap<String, f64> = stages.iter().cloned().collect();
        Timings {
            build: get("build"),
            cast: get("cast"),
            total: stages.iter().map(|(_, t)| t).sum(),
            stages: map,
        }
    }
}
