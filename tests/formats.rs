//! The CSV and binary particle formats: round trips and documented errors.

use std::path::Path;
use topocast::{Error, ParticleSet};

fn write(name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("topocast-formats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn sample_set() -> ParticleSet {
    topocast::sim::scenes::random_set(50, 0.01, 0.2, 7)
}

#[test]
fn csv_round_trip_keeps_every_value() {
    let set = sample_set();
    let p = write("round.csv", set.to_csv().as_bytes());
    let back = ParticleSet::load(&p).unwrap();
    assert_eq!(back, set);
}

#[test]
fn csv_columns_in_any_order_and_mass_density_recognised() {
    let p = write(
        "order.csv",
        b"density,h,z,temp,y,x,mass\n1000,0.1,3,7.5,2,1,0.5\n",
    );
    let set = ParticleSet::load(&p).unwrap();
    assert_eq!(set.positions, vec![[1.0, 2.0, 3.0]]);
    assert_eq!(set.support, vec![0.1]);
    assert_eq!(set.field("temp"), Some(&[7.5f32][..]));
    assert_eq!(set.volumes(), Some(vec![0.5 / 1000.0]));
}

fn parse_error(bytes: &[u8]) -> (usize, usize, String) {
    match ParticleSet::load(&write("bad.csv", bytes)) {
        Err(Error::Parse {
            line,
            column,
            message,
            ..
        }) => (line, column, message),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn csv_errors_name_line_and_column() {
    let (line, column, message) = parse_error(b"x,y,z,h,q\n0,0,0,0.1,1\n0,0,zero,0.1,1\n");
    assert_eq!((line, column), (3, 3), "{message}");
    assert!(message.contains("'zero' is not a number"), "{message}");

    let (line, _, message) = parse_error(b"x,y,z,h\n0,0,0,0.1\n0,0,0\n");
    assert_eq!(line, 3);
    assert!(message.contains("expected 4 columns"), "{message}");

    let (line, _, message) = parse_error(b"x,y,h,q\n0,0,0.1,1\n");
    assert_eq!(line, 1);
    assert!(message.contains("lacks column 'z'"), "{message}");

    let (_, column, message) = parse_error(b"x,y,z,h,q,q\n0,0,0,0.1,1,1\n");
    assert_eq!(column, 6);
    assert!(message.contains("appears twice"), "{message}");
}

#[test]
fn invalid_values_name_the_record() {
    for (bytes, needle) in [
        (
            &b"x,y,z,h\n0,0,0,0.1\n0,0,0,0\n"[..],
            "particle 1: support radius",
        ),
        (&b"x,y,z,h\n0,0,0,-1\n"[..], "particle 0: support radius"),
        (&b"x,y,z,h\nnan,0,0,0.1\n"[..], "particle 0: position"),
        (&b"x,y,z,h,q\n0,0,0,0.1,inf\n"[..], "field 'q'"),
    ] {
        match ParticleSet::load(&write("invalid.csv", bytes)) {
            Err(Error::Invalid(m)) => assert!(m.contains(needle), "{m}"),
            other => panic!("expected an invalid-input error for {needle}, got {other:?}"),
        }
    }
}

#[test]
fn binary_round_trip_keeps_every_value() {
    let set = sample_set();
    let p = write("round.tpc", &set.to_binary());
    assert_eq!(ParticleSet::load(&p).unwrap(), set);
}

fn binary_error(bytes: &[u8]) -> (u64, String) {
    match ParticleSet::from_binary(bytes, Path::new("x.tpc")) {
        Err(Error::Binary {
            offset, message, ..
        }) => (offset, message),
        other => panic!("expected a binary-format error, got {other:?}"),
    }
}

#[test]
fn binary_errors_name_the_byte_offset() {
    let good = sample_set().to_binary();
    // Truncated inside the data.
    let (offset, message) = binary_error(&good[..good.len() - 3]);
    assert_eq!(offset, good.len() as u64 - 3);
    assert!(message.contains("truncated"), "{message}");
    // Truncated inside the header.
    let (offset, message) = binary_error(&good[..10]);
    assert_eq!(offset, 8);
    assert!(message.contains("particle count"), "{message}");
    // Trailing garbage.
    let mut long = good.clone();
    long.extend_from_slice(&[0, 0, 0, 0]);
    let (offset, message) = binary_error(&long);
    assert_eq!(offset, good.len() as u64);
    assert!(message.contains("trailing"), "{message}");
    // Wrong version.
    let mut v2 = good.clone();
    v2[4] = 2;
    let (offset, _) = binary_error(&v2);
    assert_eq!(offset, 4);
    // An absurd count is refused before anything is allocated.
    let mut absurd = good.clone();
    absurd[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
    let (_, message) = binary_error(&absurd);
    assert!(
        message.contains("implausible") || message.contains("truncated"),
        "{message}"
    );
}

#[test]
fn points_file_needs_xyz_header_and_finite_numbers() {
    let ok = write("points.csv", b"x,y,z\n0.5,0.5,0.5\n1,2,3\n");
    assert_eq!(
        topocast::data::particles::load_points(&ok).unwrap(),
        vec![[0.5, 0.5, 0.5], [1.0, 2.0, 3.0]]
    );
    let bad = write("points-bad.csv", b"x,y,z\n0.5,0.5\n");
    assert!(matches!(
        topocast::data::particles::load_points(&bad),
        Err(Error::Parse { line: 2, .. })
    ));
    let nan = write("points-nan.csv", b"x,y,z\n0.5,nan,0.5\n");
    assert!(matches!(
        topocast::data::particles::load_points(&nan),
        Err(Error::Parse {
            line: 2,
            column: 2,
            ..
        })
    ));
}

/// The real files of ../shared/data when this checkout has them (they are
/// not part of the repository).
fn shared_data(rel: &str) -> Option<std::path::PathBuf> {
    let mut candidates = Vec::new();
    if let Some(d) = std::env::var_os("TOPOCAST_DATA") {
        candidates.push(std::path::PathBuf::from(d).join(rel));
    }
    candidates.push(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data")
            .join(rel),
    );
    candidates.push(std::path::Path::new("/work/shared/data").join(rel));
    let found = candidates.into_iter().find(|p| p.exists());
    if found.is_none() {
        eprintln!("{rel} not found (set TOPOCAST_DATA): skipped");
    }
    found
}

#[test]
fn splishsplash_vtk_and_bgeo_twins_load_the_same_particles() {
    use topocast::data::formats::LoadOptions;
    let (Some(vtk), Some(bgeo)) = (
        shared_data("splishsplash-dam/ParticleData_Fluid_5.vtk"),
        shared_data("splishsplash-dam/ParticleData_Fluid_5.bgeo"),
    ) else {
        return;
    };
    let options = LoadOptions {
        support_radius: Some(0.1),
    };
    let a = ParticleSet::load_with(&vtk, &options).unwrap();
    let b = ParticleSet::load_with(&bgeo, &options).unwrap();
    assert_eq!(a.len(), 6859);
    // This bgeo twin (../shared/data) stores every particle's id bits where x
    // belongs (partio's record is x y z w, then the attributes; its x word
    // equals the id attribute in all 6859 records, its y, z and attributes equal
    // the VTK file's): read byte-exactly, x cannot match the VTK file's.
    let ids = b.field("id").unwrap();
    for (i, (pa, pb)) in a.positions.iter().zip(&b.positions).enumerate() {
        assert_eq!((pa[1], pa[2]), (pb[1], pb[2]), "y, z of particle {i}");
        assert!(
            pa[0] == pb[0] || pb[0].to_bits() == ids[i] as u32,
            "x of particle {i}: {} / {}",
            pa[0],
            pb[0]
        );
    }
    for name in [
        "density",
        "velocity",
        "velocity.x",
        "velocity.y",
        "velocity.z",
        "id",
    ] {
        let (fa, fb) = (a.field(name).unwrap(), b.field(name).unwrap());
        let worst = fa
            .iter()
            .zip(fb)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert_eq!(fa, fb, "field {name} differs by up to {worst}");
    }
    // The magnitude of the vector attribute.
    let v = a.field("velocity").unwrap();
    let (x, y, z) = (
        a.field("velocity.x").unwrap(),
        a.field("velocity.y").unwrap(),
        a.field("velocity.z").unwrap(),
    );
    for i in 0..a.len() {
        assert!(
            (v[i] - (x[i] * x[i] + y[i] * y[i] + z[i] * z[i]).sqrt()).abs() <= 1e-6 * v[i].max(1.0)
        );
    }
    // Without a support radius: a clear error, nothing loaded.
    let err = ParticleSet::load(&vtk).unwrap_err().to_string();
    assert!(err.contains("--support-radius"), "{err}");
}

#[test]
fn vtk_ascii_polydata_matches_the_csv_route() {
    use topocast::data::formats::LoadOptions;
    let set = topocast::sim::scenes::random_set(40, 0.1, 0.3, 9);
    let mut vtk =
        String::from("# vtk DataFile Version 3.0\nwritten by a test\nASCII\nDATASET POLYDATA\n");
    vtk += &format!("POINTS {} float\n", set.len());
    for p in &set.positions {
        vtk += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    vtk += &format!("VERTICES {} {}\n", set.len(), 2 * set.len());
    for i in 0..set.len() {
        vtk += &format!("1 {i}\n");
    }
    vtk += &format!(
        "POINT_DATA {}\nSCALARS value float 1\nLOOKUP_TABLE default\n",
        set.len()
    );
    for v in set.field("value").unwrap() {
        vtk += &format!("{v}\n");
    }
    vtk += "VECTORS velocity float\n";
    for p in &set.positions {
        vtk += &format!("{} {} {}\n", p[1], -p[0], 0.5);
    }
    vtk += "FIELD FieldData 1\nh 1 40 double\n";
    for h in &set.support {
        vtk += &format!("{h} ");
    }
    vtk += "\n";
    let path = write("ascii.vtk", vtk.as_bytes());
    // The supports ride in a FIELD array here; --support-radius is still required.
    assert!(ParticleSet::load(&path)
        .unwrap_err()
        .to_string()
        .contains("--support-radius"));
    let loaded = ParticleSet::load_with(
        &path,
        &LoadOptions {
            support_radius: Some(0.2),
        },
    )
    .unwrap();
    assert_eq!(loaded.len(), 40);
    for (a, b) in loaded.positions.iter().zip(&set.positions) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-6 * b[k].abs().max(1.0));
        }
    }
    let v = loaded.field("value").unwrap();
    for (a, b) in v.iter().zip(set.field("value").unwrap()) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0));
    }
    let vx = loaded.field("velocity.x").unwrap();
    let vm = loaded.field("velocity").unwrap();
    for (i, p) in set.positions.iter().enumerate() {
        assert!((vx[i] - p[1]).abs() <= 1e-6);
        let m = (p[1] * p[1] + p[0] * p[0] + 0.25).sqrt();
        assert!((vm[i] - m).abs() <= 1e-6 * m.max(1.0));
    }
    // The same particles through CSV evaluate eq. (1) identically (reference, f64).
    let mut csv_set = set.clone();
    csv_set.support = vec![0.2; 40];
    let csv_path = write("ascii.csv", csv_set.to_csv().as_bytes());
    let csv = ParticleSet::load(&csv_path).unwrap();
    let f = |s: &ParticleSet| {
        topocast::render::reference::ReferenceField::new(
            s,
            s.field("value").unwrap(),
            topocast::Kernel::default(),
            topocast::Interpolant::default(),
        )
    };
    let (fa, fb) = (f(&loaded), f(&csv));
    for p in set.positions.iter().take(10) {
        let x = glam::DVec3::new(p[0] as f64 + 0.01, p[1] as f64, p[2] as f64);
        let (a, b) = (fa.value(x).unwrap(), fb.value(x).unwrap());
        assert!((a - b).abs() <= 1e-6, "{a} vs {b}");
    }
}

#[test]
fn malformed_and_truncated_vtk_name_the_line_or_byte() {
    use topocast::data::formats::LoadOptions;
    let opts = LoadOptions {
        support_radius: Some(0.1),
    };
    let bad =
        "# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 2 float\n0 0 0\n1 x 1\n";
    let err = ParticleSet::load_with(&write("bad.vtk", bad.as_bytes()), &opts).unwrap_err();
    assert!(matches!(err, Error::Parse { line: 7, .. }), "{err}");
    assert!(err.to_string().contains("'x' is not a number"), "{err}");
    let short = "# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n0 0 0\n";
    let err = ParticleSet::load_with(&write("short.vtk", short.as_bytes()), &opts).unwrap_err();
    assert!(err.to_string().contains("ends before"), "{err}");
    let mut binary =
        b"# vtk DataFile Version 3.0\nt\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 float\n"
            .to_vec();
    binary.extend_from_slice(&[0u8; 20]); // 4 points need 48 bytes
    let err = ParticleSet::load_with(&write("trunc.vtk", &binary), &opts).unwrap_err();
    assert!(matches!(err, Error::Binary { offset: 77, .. }), "{err}");
    let image = "# vtk DataFile Version 3.0\nt\nASCII\nDATASET STRUCTURED_POINTS\n";
    let err = ParticleSet::load_with(&write("grid.vtk", image.as_bytes()), &opts).unwrap_err();
    assert!(
        err.to_string().contains("POLYDATA and UNSTRUCTURED_GRID"),
        "{err}"
    );
    // A truncated bgeo (its header cut short).
    let err =
        ParticleSet::load_with(&write("cut.bgeo", b"BgeoV\0\0\0\x05\0\0"), &opts).unwrap_err();
    assert!(
        matches!(err, Error::Binary { .. }) && err.to_string().contains("truncated"),
        "{err}"
    );
}

#[test]
fn phantom_dump_gives_support_2h_mass_and_density() {
    let Some(dump) = shared_data("phantom-sedov/sedov_00004") else {
        return;
    };
    let set = ParticleSet::load(&dump).unwrap();
    assert_eq!(set.len(), 44928);
    let (lo, hi) = set
        .support
        .iter()
        .fold((f32::MAX, 0.0f32), |(a, b), h| (a.min(*h), b.max(*h)));
    // Phantom's h spans 0.026..0.083 here; the support is 2h.
    assert!(lo > 2.0 * 0.025 && hi < 2.0 * 0.085, "support {lo}..{hi}");
    let h = set.field("smoothing_length").unwrap();
    assert!(h
        .iter()
        .zip(&set.support)
        .all(|(h, s)| (2.0 * h - s).abs() <= 1e-7 * s));
    let mass = set.field("mass").unwrap();
    assert!(
        mass.iter().all(|m| (m - 2.2178e-5).abs() < 1e-8),
        "massoftype"
    );
    let rho = set.field("density").unwrap();
    for i in (0..set.len()).step_by(997) {
        let h = set.support[i] as f64 / 2.0;
        let want = mass[i] as f64 * (1.2 / h).powi(3);
        assert!(
            (rho[i] as f64 - want).abs() <= 1e-5 * want,
            "density of {i}"
        );
    }
    assert!(set.positions.iter().flatten().all(|x| x.abs() < 0.5));
    for name in ["u", "velocity", "velocity.x", "iorig", "alpha"] {
        assert!(
            set.field(name).is_some(),
            "field {name}; have {:?}",
            set.field_names()
        );
    }
    // Truncated anywhere: an error with the offset, nothing loaded.
    let bytes = std::fs::read(&dump).unwrap();
    for cut in [10usize, 600, 2100, bytes.len() - 100] {
        let err = ParticleSet::load(&write("cut.phantom", &bytes[..cut])).unwrap_err();
        assert!(matches!(err, Error::Binary { .. }), "cut at {cut}: {err}");
        assert!(err.to_string().contains("truncated"), "cut at {cut}: {err}");
    }
}

/// `sample` through each loader agrees with the CSV route of the same particles.
#[test]
fn every_loader_agrees_with_its_csv_route() {
    use topocast::data::formats::LoadOptions;
    let files = [
        (
            "splishsplash-dam/ParticleData_Fluid_5.vtk",
            Some(0.1f32),
            "velocity",
        ),
        (
            "splishsplash-dam/ParticleData_Fluid_5.bgeo",
            Some(0.1),
            "velocity",
        ),
        ("phantom-sedov/sedov_00004", None, "density"),
    ];
    for (rel, radius, field) in files {
        let Some(path) = shared_data(rel) else {
            continue;
        };
        let set = ParticleSet::load_with(
            &path,
            &LoadOptions {
                support_radius: radius,
            },
        )
        .unwrap();
        let csv = ParticleSet::load(&write("route.csv", set.to_csv().as_bytes())).unwrap();
        let f = |s: &ParticleSet| {
            topocast::render::reference::ReferenceField::new(
                s,
                s.field(field).unwrap(),
                topocast::Kernel::default(),
                topocast::Interpolant::default(),
            )
        };
        let (fa, fb) = (f(&set), f(&csv));
        let mut compared = 0;
        for p in set.positions.iter().step_by(set.len() / 50) {
            let x = glam::DVec3::new(p[0] as f64, p[1] as f64 + 0.003, p[2] as f64);
            if let (Some(a), Some(b)) = (fa.value(x), fb.value(x)) {
                assert!(
                    (a - b).abs() <= 1e-6 * a.abs().max(1.0),
                    "{rel}: {a} vs {b}"
                );
                compared += 1;
            }
        }
        assert!(compared > 20, "{rel}: {compared} points compared");
    }
}

#[test]
fn a_fresh_splishsplash_twin_loads_identically() {
    use topocast::data::formats::LoadOptions;
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/splishsplash-dam-fresh");
    let options = LoadOptions {
        support_radius: Some(0.1),
    };
    let a = ParticleSet::load_with(&dir.join("ParticleData_Fluid_2.vtk"), &options).unwrap();
    let b = ParticleSet::load_with(&dir.join("ParticleData_Fluid_2.bgeo"), &options).unwrap();
    assert_eq!(a.len(), 6859);
    assert_eq!(a.positions, b.positions);
    for (name, values) in &a.fields {
        assert_eq!(Some(values.as_slice()), b.field(name), "field {name}");
    }
}
