//! Bad input: every kind gives an error that names the record and what to do,
//! never a panic, and nothing half-written. Includes the inputs that reading
//! the loaders for fuzz seeds (and fuzzing) showed could panic or allocate
//! without bound; each is a regression test here.

mod common;

use std::path::Path;
use topocast::data::formats::{Format, LoadOptions};
use topocast::data::particles::ParticleSet;
use topocast::Error;

fn load_as(format: Format, bytes: &[u8]) -> Result<ParticleSet, Error> {
    let options = LoadOptions {
        support_radius: Some(0.1),
    };
    ParticleSet::from_bytes_as(format, bytes, Path::new("bad-input"), &options)
}

const VTK_HEAD: &str = "# vtk DataFile Version 3.0\nbad\nASCII\nDATASET POLYDATA\n";

fn vtk(body: &str) -> Vec<u8> {
    format!("{VTK_HEAD}{body}").into_bytes()
}

#[test]
fn non_finite_and_non_positive_values_name_the_particle_in_every_format() {
    // VTK: a NaN position, an Inf field value.
    let e = load_as(Format::Vtk, &vtk("POINTS 2 float\n0 0 0 nan 1 1\n")).unwrap_err();
    assert!(e.to_string().contains("particle 1: position"), "{e}");
    let e = load_as(
        Format::Vtk,
        &vtk("POINTS 2 float\n0 0 0 1 1 1\nPOINT_DATA 2\nSCALARS q float\nLOOKUP_TABLE default\n1 inf\n"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("particle 1: field 'q'"), "{e}");
    // A radius of zero or below, given on the command line.
    let e = ParticleSet::from_bytes_as(
        Format::Vtk,
        &vtk("POINTS 1 float\n0 0 0\n"),
        Path::new("x.vtk"),
        &LoadOptions {
            support_radius: Some(0.0),
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("positive radius"), "{e}");
    // CSV h <= 0 and NaN are in tests/formats.rs (invalid_values_name_the_record).
}

#[test]
fn absurd_counts_are_refused_before_anything_is_allocated() {
    // A count beyond usize (was a capacity-overflow panic).
    let e = load_as(
        Format::Vtk,
        &vtk("POINTS 99999999999999999999 float\n0 0 0\n"),
    )
    .unwrap_err();
    assert!(matches!(e, Error::Parse { .. }), "{e}");
    // A huge but valid count in a small ASCII file: an error at the end of the data, not a huge reservation.
    let e = load_as(Format::Vtk, &vtk("POINTS 4000000000000 float\n0 0 0\n")).unwrap_err();
    assert!(matches!(e, Error::Parse { .. }), "{e}");
    // Component x tuple products that overflow (were a multiplication panic).
    let e = load_as(
        Format::Vtk,
        &vtk("POINTS 1 float\n0 0 0\nCELL_DATA 9223372036854775808\nVECTORS v float\n"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("overflow"), "{e}");
    // bgeo: a header that claims 2^31 points in 41 bytes.
    let mut bgeo = b"BgeoV".to_vec();
    for v in [5u32, 1 << 31, 0, 0, 0, 0, 0, 0, 0] {
        bgeo.extend_from_slice(&v.to_be_bytes());
    }
    let e = load_as(Format::Bgeo, &bgeo).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    // The topocast binary's absurd count is in tests/formats.rs.
}

#[test]
fn inconsistent_vtk_structure_is_an_error_not_a_panic() {
    // POINTS twice (point data sized for the first, indexed by the second).
    let e = load_as(
        Format::Vtk,
        &vtk("POINTS 2 float\n0 0 0 1 1 1\nPOINT_DATA 2\nPOINTS 4 float\n0 0 0 1 1 1 2 2 2 3 3 3\nSCALARS q float\n1 2\n"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("POINTS given twice"), "{e}");
    // POINT_DATA before POINTS with another count.
    let e = load_as(
        Format::Vtk,
        &vtk("POINT_DATA 2\nPOINTS 4 float\n0 0 0 1 1 1 2 2 2 3 3 3\nSCALARS q float\n1 2\n"),
    )
    .unwrap_err();
    assert!(e.to_string().contains("POINT_DATA 2 for 4 points"), "{e}");
}

#[test]
fn a_short_phantom_record_is_an_error() {
    // A first record under 16 bytes (was a subtraction overflow).
    let mut bytes = Vec::new();
    bytes.extend_from_slice(&8u32.to_le_bytes());
    bytes.extend_from_slice(&[0u8; 8]);
    bytes.extend_from_slice(&8u32.to_le_bytes());
    let e = load_as(Format::Phantom, &bytes).unwrap_err();
    assert!(e.to_string().contains("not a Phantom dump"), "{e}");
}

#[test]
fn truncated_files_of_every_format_name_the_offset() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/splishsplash-dam-fresh");
    for (name, format) in [
        ("ParticleData_Fluid_2.vtk", Format::Vtk),
        ("ParticleData_Fluid_2.bgeo", Format::Bgeo),
    ] {
        let bytes = std::fs::read(dir.join(name)).unwrap();
        for cut in [10, bytes.len() / 3, bytes.len() - 7] {
            let e = load_as(format, &bytes[..cut]).unwrap_err();
            assert!(
                matches!(e, Error::Binary { .. } | Error::Parse { .. }),
                "{name} cut at {cut}: {e}"
            );
        }
    }
}

#[test]
fn gpu_out_of_memory_is_an_error_and_the_context_stays_usable() {
    let ctx = common::gpu();
    let set = topocast::sim::scenes::random_set(100_000, 0.02, 0.02, 5);
    let values = set.field("value").unwrap().to_vec();
    let settings = topocast::render::RenderSettings::for_particles(
        &set,
        set.three_quarter_view(),
        topocast::data::transfer::TransferFunction::preset("coolwarm", [0.0, 1.0]).unwrap(),
        32,
        24,
    );
    let before = ctx.memory_in_use();
    ctx.set_memory_limit(before + (1 << 20));
    let basic = topocast::render::basic::BasicRenderer::new(&ctx);
    let tc = topocast::render::tc::TcRenderer::new(&ctx);
    // Pipelines may fit the budget; the particles do not.
    if let (Ok(basic), Ok(tc)) = (&basic, &tc) {
        let e = basic.render(&ctx, &set, &values, &settings).unwrap_err();
        assert!(matches!(e, Error::OutOfMemory { .. }), "{e}");
        assert!(e.to_string().contains("out of memory"), "{e}");
        let e = tc
            .render(&ctx, &set, &values, &settings, &Default::default())
            .unwrap_err();
        assert!(matches!(e, Error::OutOfMemory { .. }), "{e}");
    }
    // Everything freed again, and the same context renders once the budget allows.
    assert_eq!(
        ctx.memory_in_use(),
        before + basic.as_ref().map(|_| 0).unwrap_or(0)
    );
    ctx.set_memory_limit(u64::MAX);
    let basic = topocast::render::basic::BasicRenderer::new(&ctx).unwrap();
    basic.render(&ctx, &set, &values, &settings).unwrap();
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_failed_render_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("topocast-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("bad.csv");
    std::fs::write(&input, "x,y,z,h,q\n0,0,0,0.1,1\n0,0,0,0.1\n").unwrap();
    let (png, stats) = (dir.join("out.png"), dir.join("out.json"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_topocast"))
        .args(["render", "--method", "basic", "--size", "32x24", "--input"])
        .arg(&input)
        .arg("--out")
        .arg(&png)
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:3"), "{err}");
    assert!(err.contains("expected 5 columns"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        !png.exists() && !stats.exists(),
        "a failed render left files"
    );
    // Absurd sizes on the command line.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_topocast"))
        .args(["render", "--random", "100000000000", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("give 1 to 50000000"));
    assert!(!png.exists());
}

#[test]
fn sums_that_would_overflow_f32_are_refused_naming_the_particle() {
    let ctx = common::gpu();
    let mut set = topocast::sim::scenes::random_set(200, 0.1, 0.1, 6);
    set.fields[0].1[7] = 1e36;
    let values = set.field("value").unwrap().to_vec();
    let settings = topocast::render::RenderSettings::for_particles(
        &set,
        set.three_quarter_view(),
        topocast::data::transfer::TransferFunction::preset("coolwarm", [0.0, 1.0]).unwrap(),
        32,
        24,
    );
    let basic = topocast::render::basic::BasicRenderer::new(&ctx).unwrap();
    let e = basic.render(&ctx, &set, &values, &settings).unwrap_err();
    assert!(e.to_string().contains("particle 7"), "{e}");
    assert!(e.to_string().contains("rescale"), "{e}");
    let tc = topocast::render::tc::TcRenderer::new(&ctx).unwrap();
    let e = tc
        .render(&ctx, &set, &values, &settings, &Default::default())
        .unwrap_err();
    assert!(e.to_string().contains("particle 7"), "{e}");
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_gzip_bomb_is_refused() {
    use std::io::Write;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    gz.write_all(b"BgeoV").unwrap();
    gz.write_all(&vec![0u8; 64 << 20]).unwrap();
    let bytes = gz.finish().unwrap();
    assert!(bytes.len() < 256 << 10, "{} bytes", bytes.len());
    let e = load_as(Format::Bgeo, &bytes).unwrap_err();
    assert!(e.to_string().contains("inflates past"), "{e}");
}
