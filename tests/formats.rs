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
    topocast::scenes::random_set(50, 0.01, 0.2, 7)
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
        topocast::particles::load_points(&ok).unwrap(),
        vec![[0.5, 0.5, 0.5], [1.0, 2.0, 3.0]]
    );
    let bad = write("points-bad.csv", b"x,y,z\n0.5,0.5\n");
    assert!(matches!(
        topocast::particles::load_points(&bad),
        Err(Error::Parse { line: 2, .. })
    ));
    let nan = write("points-nan.csv", b"x,y,z\n0.5,nan,0.5\n");
    assert!(matches!(
        topocast::particles::load_points(&nan),
        Err(Error::Parse {
            line: 2,
            column: 2,
            ..
        })
    ));
}
