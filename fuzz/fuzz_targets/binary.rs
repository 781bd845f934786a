//! The binary loader on arbitrary bytes: it may refuse them, never panic, hang
//! or allocate without bound.
#![no_main]
use libfuzzer_sys::fuzz_target;
use topocast::data::formats::{Format, LoadOptions};
use topocast::data::particles::ParticleSet;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz-input");
    for options in [LoadOptions::default(), LoadOptions { support_radius: Some(0.1) }] {
        let _ = ParticleSet::from_bytes_as(Format::TopocastBinary, data, path, &options);
    }
});
