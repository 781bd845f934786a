//! The points CSV of `topocast sample` on arbitrary bytes: refused or read,
//! never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = topocast::data::particles::parse_points(data, std::path::Path::new("fuzz-input"));
});
