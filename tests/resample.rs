//! `slice` and `grid` (src/app/resample.rs): the GPU paths against their
//! f64 twin, NaN exactly where the twin has no coverage, bit-identical
//! reruns; the files the commands write.

mod common;

use topocast::app::resample::{evaluate_lattice, grid_points, slice_points, Axis, Sampler};
use topocast::render::lattice::Lattice;
use topocast::sim::scenes;
use topocast::{Interpolant, Kernel};

fn agree(name: &str, gpu: &[f32], cpu: &[f32], scale: f32) {
    let (covered, _) = common::agree_with_twin(name, gpu, cpu, scale);
    assert!(
        covered > gpu.len() / 20,
        "{name}: only {covered} of {} covered",
        gpu.len()
    );
    assert!(
        covered < gpu.len(),
        "{name}: some points lie outside every support"
    );
}

#[test]
fn slices_and_grids_match_their_f64_twin_and_rerun_bit_identically() {
    // Random particles in the unit cube, about 30 neighbours each.
    let n = 4000;
    let h = 2.0 * (1.0 / n as f32).cbrt();
    let mut owned = scenes::random_set(n, h, h, 7);
    // Mass and density for the SPH interpolant: volumes 1/n fill the unit cube.
    owned.fields.push(("density".into(), vec![1000.0; n]));
    owned
        .fields
        .push(("mass".into(), vec![1000.0 / n as f32; n]));
    let set = &owned;
    let values = set.field("value").unwrap();
    let scale = values.iter().fold(0f32, |m, v| m.max(v.abs()));
    let (lo, hi) = set.support_bounds();
    let window = topocast::app::resample::default_window(set, Axis::Y, 61, 47);
    // Through a particle (off the lattice of the others by a little).
    let through = 0.5013;
    let slice = slice_points(Axis::Y, through, window, 61, 47);
    let slice_lattice = Lattice::plane(Axis::Y, through, window, 61, 47);
    let bounds = [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]].map(f64::from);
    let grid = grid_points(bounds, [23, 17, 19]);
    let grid_lattice = Lattice::cells(bounds, [23, 17, 19]);
    let ctx = common::gpu();
    for (what, points, lattice) in [
        ("slice", &slice, &slice_lattice),
        ("grid", &grid, &grid_lattice),
    ] {
        for (kernel, interpolant) in [
            (Kernel::WendlandC2, Interpolant::Shepard),
            (Kernel::QuinticSpline, Interpolant::Shepard),
            (Kernel::CubicSpline, Interpolant::Sph),
        ] {
            let run = |s| {
                evaluate_lattice(
                    s,
                    Some(&ctx),
                    set,
                    values,
                    lattice,
                    points,
                    kernel,
                    interpolant,
                    8,
                )
                .unwrap()
                .values()
            };
            let cpu = run(Sampler::Reference);
            for sampler in [Sampler::Bricks, Sampler::Tc, Sampler::Basic] {
                let gpu = run(sampler);
                agree(&format!("{what} {kernel:?} {sampler:?}"), &gpu, &cpu, scale);
                let again = run(sampler);
                assert!(
                    gpu.iter()
                        .zip(&again)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{what} {sampler:?}: a rerun differs"
                );
            }
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_value_that_is_not_finite_spoils_only_its_own_support() {
    // The gather skips its select on u < 1 only where every factor is
    // finite; one infinite or NaN value must still reach exactly the
    // points its support covers, as in the twin.
    let n = 3000;
    let h = 2.0 * (1.0 / n as f32).cbrt();
    let set0 = scenes::random_set(n, h, h, 11);
    let (lo, hi) = set0.support_bounds();
    let bounds = [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]].map(f64::from);
    let window = topocast::app::resample::default_window(&set0, Axis::Z, 53, 41);
    let ctx = common::gpu();
    for bad in [f32::INFINITY, f32::NAN] {
        let mut set = set0.clone();
        // The particle nearest the middle of the box.
        let spoilt = (0..n)
            .min_by(|a, b| {
                let d = |i: usize| {
                    let p = set.positions[i];
                    (p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2) + (p[2] - 0.5).powi(2)
                };
                d(*a).total_cmp(&d(*b))
            })
            .unwrap();
        let at = set.positions[spoilt][2] as f64;
        let values = {
            let v = set.field("value").unwrap().to_vec();
            let mut v = v;
            v[spoilt] = bad;
            v
        };
        set.fields.retain(|(name, _)| name != "value");
        set.fields.push(("value".into(), values.clone()));
        let scale = values
            .iter()
            .filter(|v| v.is_finite())
            .fold(0f32, |m, v| m.max(v.abs()));
        let slice = slice_points(Axis::Z, at, window, 53, 41);
        let slice_lattice = Lattice::plane(Axis::Z, at, window, 53, 41);
        let grid = grid_points(bounds, [21, 19, 17]);
        let grid_lattice = Lattice::cells(bounds, [21, 19, 17]);
        for (what, points, lattice) in [
            ("slice", &slice, &slice_lattice),
            ("grid", &grid, &grid_lattice),
        ] {
            let run = |s| {
                evaluate_lattice(
                    s,
                    Some(&ctx),
                    &set,
                    &values,
                    lattice,
                    points,
                    Kernel::CubicSpline,
                    Interpolant::Shepard,
                    8,
                )
                .unwrap()
                .values()
            };
            let cpu = run(Sampler::Reference);
            let gpu = run(Sampler::Bricks);
            let spoilt_points = cpu
                .iter()
                .filter(|c| c.is_infinite() || (bad.is_nan() && c.is_nan()))
                .count();
            let finite = cpu.iter().filter(|c| c.is_finite()).count();
            assert!(
                spoilt_points > 0 && finite > cpu.len() / 2,
                "{what} {bad}: {spoilt_points} spoilt, {finite} finite"
            );
            for (i, (g, c)) in gpu.iter().zip(&cpu).enumerate() {
                if c.is_finite() {
                    assert!(
                        (g - c).abs() <= 1e-5 * scale,
                        "{what} {bad}: point {i}: {g} against {c}"
                    );
                } else {
                    assert!(
                        g.to_bits() == c.to_bits() || (g.is_nan() && c.is_nan()),
                        "{what} {bad}: point {i}: {g} where the twin has {c}"
                    );
                }
            }
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn the_points_follow_the_documented_layout() {
    // Axis z: the image axes are (x, y); pixel (i, j) at (xmin + (i + .5) dx, ymin + (j + .5) dy).
    let p = slice_points(Axis::Z, 2.0, [0.0, 4.0, 10.0, 12.0], 4, 2);
    assert_eq!(p[0], [0.5, 10.5, 2.0]);
    assert_eq!(p[5], [1.5, 11.5, 2.0]);
    // Axis x: (y, z); axis y: (z, x).
    assert_eq!(
        slice_points(Axis::X, 7.0, [0.0, 2.0, 0.0, 2.0], 2, 2)[1],
        [7.0, 1.5, 0.5]
    );
    assert_eq!(
        slice_points(Axis::Y, 7.0, [0.0, 2.0, 0.0, 2.0], 2, 2)[1],
        [0.5, 7.0, 1.5]
    );
    // C order, i along x.
    let g = grid_points([0.0, 2.0, 0.0, 4.0, 0.0, 6.0], [2, 2, 2]);
    assert_eq!(g[0], [0.5, 1.0, 1.5]);
    assert_eq!(g[1], [1.5, 1.0, 1.5]);
    assert_eq!(g[2], [0.5, 3.0, 1.5]);
    assert_eq!(g[4], [0.5, 1.0, 4.5]);
}

#[test]
fn grid_and_slice_write_npy_vti_png_and_stats() {
    let dir = std::env::temp_dir().join(format!("topocast-resample-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_topocast");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let npy = dir.join("g.npy");
    let vti = dir.join("g.vti");
    let stats = dir.join("g.json");
    run(&[
        "grid",
        "--scene",
        "tsensor",
        "--size",
        "7x5x3",
        "--values",
        npy.to_str().unwrap(),
        "--out",
        vti.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
        "--preview",
        dir.join("g.png").to_str().unwrap(),
    ]);
    // The preview is the middle z layer: NX x NY pixels.
    let preview = image::open(dir.join("g.png")).unwrap();
    assert_eq!((preview.width(), preview.height()), (7, 5));
    let bytes = std::fs::read(&npy).unwrap();
    let header = String::from_utf8_lossy(&bytes[10..128]).into_owned();
    assert!(
        header.contains("'shape': (3, 5, 7)") && header.contains("<f4"),
        "{header}"
    );
    let text = std::fs::read_to_string(&vti).unwrap();
    assert!(
        text.contains("<ImageData WholeExtent=\"0 6 0 4 0 2\""),
        "{}",
        &text[..300]
    );
    assert!(text.contains("Name=\"concentration\""));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    for key in ["build", "cast", "total"] {
        assert!(
            json["timings_ms"][key].as_f64().is_some(),
            "timings_ms.{key}"
        );
    }
    assert_eq!(json["samples"], 105);
    assert!(
        json["device"].is_string() && json["memory_bytes"].is_u64() && json["fallbacks"].is_array()
    );
    let png = dir.join("s.png");
    let snpy = dir.join("s.npy");
    run(&[
        "slice",
        "--scene",
        "tsensor",
        "--axis",
        "z",
        "--at",
        "0.05",
        "--size",
        "40x30",
        "--out",
        png.to_str().unwrap(),
        "--values",
        snpy.to_str().unwrap(),
    ]);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (40, 30));
    let bytes = std::fs::read(&snpy).unwrap();
    assert!(String::from_utf8_lossy(&bytes[10..128]).contains("'shape': (30, 40)"));
}

#[test]
fn a_lattice_of_more_blocks_than_one_dispatch_row_is_sampled_whole() {
    // 9 x 9 x 131,088 points: 2 x 2 x 8,193 = 32,772 blocks of 8x8x16, more
    // than the 32,768 workgroups of one row of the gather's indirect
    // dispatch (a cube of so many blocks would need more points than
    // lavapipe binds sums for).
    // The SPH interpolant: where only a support's rim reaches a point,
    // Shepard's ratio of two float32 sums of near-zero weights is off by up
    // to a few 1e-5 in every GPU path, which is not what this test is about.
    let n = 3000;
    let h = 2.0 * (1.0 / n as f32).cbrt();
    let mut set = scenes::random_set(n, h, h, 9);
    set.fields.push(("density".into(), vec![1000.0; n]));
    set.fields.push(("mass".into(), vec![1000.0 / n as f32; n]));
    let values = set.field("value").unwrap();
    let scale = values.iter().fold(0f32, |m, v| m.max(v.abs()));
    // Inside the particles' cube, so every point has many supports: with
    // 5 million points some would otherwise sit on the outer rim of a single
    // support within float32 rounding, where no float32 path can tell
    // covered from not (that is the twin tests' subject, not this one's).
    let bounds = [0.2, 0.8, 0.2, 0.8, 0.2, 0.8];
    let size = [9, 9, 131_088];
    let lattice = Lattice::cells(bounds, size);
    let blocks: u32 = lattice
        .dims
        .iter()
        .zip(lattice.block())
        .map(|(d, b)| d.div_ceil(b))
        .product();
    assert!(blocks > 32768, "{blocks} blocks");
    let points = grid_points(bounds, size);
    let ctx = common::gpu();
    let run = |s| {
        evaluate_lattice(
            s,
            Some(&ctx),
            &set,
            values,
            &lattice,
            &points,
            Kernel::WendlandC2,
            Interpolant::Sph,
            8,
        )
        .unwrap()
        .values()
    };
    let gpu = run(Sampler::Bricks);
    let cpu = run(Sampler::Reference);
    // Every point, the last row's blocks' too, is covered and sampled.
    let (covered, _) = common::agree_with_twin("9x9x131088 grid, bricks", &gpu, &cpu, scale);
    assert_eq!(covered, gpu.len(), "some points not covered");
    common::assert_validation_clean(&ctx);
}
