//! `project` (src/render/projection.rs): the GPU column gather against its
//! f64 twin on every axis, normalised and not, with both weights; NaN
//! exactly where the twin's column meets no support; bit-identical reruns;
//! synchronization validation clean.

mod common;

use topocast::render::projection::{
    project_reference, Axis, ColumnInputs, ColumnProjector, ColumnSums, ProjectionView, Weights,
};
use topocast::render::PASS_BUDGET;
use topocast::sim::scenes;
use topocast::Kernel;

/// The twin comparison, the scale being the twin's largest |value|;
/// returns the pixels with a non-zero value.
fn agree(name: &str, gpu: &[f32], cpu: &[f32]) -> usize {
    let scale = cpu
        .iter()
        .filter(|v| v.is_finite())
        .fold(0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0, "{name}: an empty image");
    common::agree_with_twin(name, gpu, cpu, scale).1
}

#[test]
fn projections_match_their_f64_twin_and_rerun_bit_identically() {
    let n = 3000;
    let h = 2.0 * (1.0 / n as f32).cbrt();
    let mut set = scenes::random_set(n, 0.5 * h, 1.5 * h, 11);
    // Mass and density, so that both weights apply.
    let density: Vec<f32> = (0..n).map(|i| 900.0 + (i % 17) as f32 * 10.0).collect();
    let mass: Vec<f32> = (0..n).map(|i| 0.5 + (i % 5) as f32 * 0.1).collect();
    set.fields.push(("density".into(), density));
    set.fields.push(("mass".into(), mass));
    let values = set.field("value").unwrap().to_vec();
    let ctx = common::gpu();
    let projector = ColumnProjector::new(&ctx).unwrap();
    let (lo, _) = set.support_bounds();
    for (axis, kernel, weights, field) in [
        (Axis::Z, Kernel::WendlandC2, Weights::Sph, None),
        (Axis::X, Kernel::CubicSpline, Weights::Unit, Some(&values)),
        (Axis::Y, Kernel::QuinticSpline, Weights::Sph, Some(&values)),
    ] {
        let inputs = ColumnInputs::new(&set, field.map(|v| v.as_slice()), weights).unwrap();
        // A window wider than the particles on one side, so that some lines meet nothing.
        let (u, v) = axis.image_axes();
        let view = ProjectionView {
            axis,
            window: [lo[u] as f64 - 0.3, 1.1, lo[v] as f64, 1.05],
            width: 53,
            height: 41,
        };
        let cpu = project_reference(&set, &inputs, kernel, &view);
        let (gpu, _) = projector
            .project(&ctx, &set, &inputs, kernel, &view)
            .unwrap();
        let gpu_sums = ColumnSums::from_gpu(&gpu);
        for normalize in [false, true] {
            let name = format!("{axis:?} {kernel:?} {weights:?} normalize {normalize}");
            let covered = agree(&name, &gpu_sums.values(normalize), &cpu.values(normalize));
            let pixels = (view.width * view.height) as usize;
            assert!(covered > pixels / 2, "{name}: only {covered} covered");
            assert!(covered < pixels, "{name}: every line meets a support");
        }
        // Unnormalised, an uncovered pixel is exactly zero; normalised, NaN.
        let open = cpu.denominator.iter().position(|d| *d == 0.0).unwrap();
        assert_eq!(gpu_sums.values(false)[open], 0.0);
        assert!(gpu_sums.values(true)[open].is_nan());
        let (again, _) = projector
            .project(&ctx, &set, &inputs, kernel, &view)
            .unwrap();
        assert!(
            gpu.iter()
                .flatten()
                .zip(again.iter().flatten())
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{axis:?}: a rerun differs"
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_list_longer_than_a_pass_resumes_to_the_twin() {
    // 150,000 supports that each cover the whole 16x16 image: one brick
    // whose list outlasts the first submission's 8 passes (a pass takes
    // fewer than PASS_BUDGET pairs at any subgroup size), so the gather
    // resumes over later passes (dispatched by lattice/pass_args) and in a
    // later submission.
    let n = 150_000;
    let set = scenes::random_set(n, 2.0, 2.5, 5);
    let values = set.field("value").unwrap().to_vec();
    let ctx = common::gpu();
    let projector = ColumnProjector::new(&ctx).unwrap();
    let inputs = ColumnInputs::new(&set, Some(&values), Weights::Unit).unwrap();
    let view = ProjectionView {
        axis: Axis::Z,
        window: [0.2, 0.8, 0.2, 0.8],
        width: 16,
        height: 16,
    };
    let cpu = project_reference(&set, &inputs, Kernel::CubicSpline, &view);
    let (gpu, times) = projector
        .project(&ctx, &set, &inputs, Kernel::CubicSpline, &view)
        .unwrap();
    assert!(
        times.pairs > 8 * PASS_BUDGET as u64,
        "{} pairs fit 8 passes",
        times.pairs
    );
    assert!(times.passes > 8, "{} passes", times.passes);
    // The sums themselves, within 1e-4: f32 sums of 150,000 terms are
    // only within about 1e-5 of the twin, and a pass lost or taken twice
    // (up to PASS_BUDGET pairs) moves them by several per cent.
    let gpu_sums = ColumnSums::from_gpu(&gpu);
    for (name, got, want) in [
        ("numerator", &gpu_sums.numerator, &cpu.numerator),
        ("denominator", &gpu_sums.denominator, &cpu.denominator),
    ] {
        let scale = want.iter().fold(0f64, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        for (i, (g, c)) in got.iter().zip(want.iter()).enumerate() {
            assert!(
                (g - c).abs() <= 1e-4 * scale,
                "resumed {name}: point {i}: {g} against {c} (scale {scale})"
            );
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn surface_density_integrates_to_the_total_mass() {
    // Sum over pixels of sum_i m_i Y_i dx dy = sum_i m_i when every support
    // lies inside the window: the column kernel integrates to 1 over the plane.
    let n = 400;
    let mut set = scenes::random_set(n, 0.08, 0.12, 3);
    let density = vec![1000.0f32; n];
    let mass: Vec<f32> = (0..n).map(|i| 1.0 + (i % 3) as f32).collect();
    let total: f64 = mass.iter().map(|m| *m as f64).sum();
    set.fields.push(("density".into(), density));
    set.fields.push(("mass".into(), mass));
    let inputs = ColumnInputs::new(&set, None, Weights::Sph).unwrap();
    let view = ProjectionView {
        axis: Axis::Z,
        window: [-0.2, 1.2, -0.2, 1.2],
        width: 700,
        height: 700,
    };
    let cpu = project_reference(&set, &inputs, Kernel::WendlandC2, &view);
    let cell = (1.4 / 700.0) * (1.4 / 700.0);
    let integral: f64 = cpu.numerator.iter().sum::<f64>() * cell;
    assert!(
        (integral - total).abs() < 2e-3 * total,
        "surface density integrates to {integral}, the mass is {total}"
    );
}

#[test]
fn project_writes_npy_png_and_stats() {
    let dir = std::env::temp_dir().join(format!("topocast-project-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_topocast");
    let (npy, png, stats) = (dir.join("p.npy"), dir.join("p.png"), dir.join("p.json"));
    let out = std::process::Command::new(bin)
        .args([
            "project", "--scene", "tsensor", "--axis", "y", "--size", "48x32",
        ])
        .args(["--normalize", "--log", "--weights", "unit"])
        .arg("--values")
        .arg(&npy)
        .arg("--out")
        .arg(&png)
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&npy).unwrap();
    assert!(String::from_utf8_lossy(&bytes[10..128]).contains("'shape': (32, 48)"));
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (48, 32));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    for key in ["build", "cast", "total"] {
        assert!(
            json["timings_ms"][key].as_f64().is_some(),
            "timings_ms.{key}"
        );
    }
    assert_eq!(json["samples"], 48 * 32);
    assert_eq!(json["normalized"], true);
    assert!(
        json["device"].is_string() && json["memory_bytes"].is_u64() && json["fallbacks"].is_array()
    );
}

/// `project --view`: the particles turned into the camera's frame, then
/// projected along its view. Looking down -z from above the target it is
/// the z projection, its window moved by the target; the camera flags and
/// --axis do not mix.
#[test]
fn a_projection_along_the_view_is_the_axis_projection_when_they_agree() {
    let dir = std::env::temp_dir().join(format!("topocast-project-view-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bin = env!("CARGO_BIN_EXE_topocast");
    let run = |extra: &[&str], name: &str| -> Vec<f32> {
        let path = dir.join(name);
        let out = std::process::Command::new(bin)
            .args(["project", "--scene", "dam", "--size", "40x30"])
            .args(extra)
            .arg("--values")
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{extra:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(&path).unwrap();
        let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize + 10;
        bytemuck::pod_collect_to_vec(&bytes[header..])
    };
    let axis = run(&["--axis", "z", "--window", "0,1,0,0.75"], "axis.npy");
    let (tx, ty) = (0.4, 0.3);
    let view = run(
        &[
            "--view",
            "--eye",
            "0.4,0.3,5",
            "--target",
            "0.4,0.3,0.2",
            "--up",
            "0,1,0",
            "--window",
            &format!("{},{},{},{}", -tx, 1.0 - tx, -ty, 0.75 - ty),
        ],
        "view.npy",
    );
    let scale = axis.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0);
    for (i, (a, v)) in axis.iter().zip(&view).enumerate() {
        assert!(
            (a - v).abs() <= 1e-4 * scale,
            "pixel {i}: along z {a}, along the view {v}"
        );
    }
    // An oblique view differs.
    let oblique = run(
        &["--view", "--azimuth", "40", "--elevation", "30"],
        "oblique.npy",
    );
    assert!(oblique
        .iter()
        .zip(&axis)
        .any(|(a, b)| (a - b).abs() > 0.1 * scale));
    let mixed = std::process::Command::new(bin)
        .args([
            "project",
            "--scene",
            "dam",
            "--axis",
            "z",
            "--azimuth",
            "30",
        ])
        .args(["--size", "8x8", "--values"])
        .arg(dir.join("x.npy"))
        .output()
        .unwrap();
    assert!(!mixed.status.success());
}
