//! The command line: the names, flags and JSON keys other issues rely on.

mod common;

use std::process::Command;

fn topocast() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_topocast"));
    if std::env::var_os("TOPOCAST_VALIDATION").is_none() && common_layer_installed() {
        c.env("TOPOCAST_VALIDATION", "1");
    }
    c
}

fn common_layer_installed() -> bool {
    [
        "/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json",
        "/etc/vulkan/explicit_layer.d/VkLayer_khronos_validation.json",
    ]
    .iter()
    .any(|p| std::path::Path::new(p).exists())
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("topocast-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn render_writes_png_and_stats_with_error() {
    let png = scratch("t.png");
    let stats = scratch("t.json");
    let out = topocast()
        .args([
            "render",
            "--scene",
            "tsensor",
            "--method",
            "basic",
            "--size",
            "64x48",
            "--compare-to",
            "reference",
        ])
        .arg("--out")
        .arg(&png)
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        !stderr.contains("validation"),
        "validation output: {stderr}"
    );
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (64, 48));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    for key in [
        "method",
        "scene",
        "particles",
        "width",
        "height",
        "device",
        "timings_ms",
        "error",
    ] {
        assert!(json.get(key).is_some(), "stats lack '{key}': {json}");
    }
    for key in ["build", "cast", "total"] {
        assert!(
            json["timings_ms"][key].as_f64().unwrap() > 0.0,
            "timings_ms.{key}"
        );
    }
    for key in [
        "rmse",
        "max_abs",
        "psnr_db",
        "frac_pixels_over_3pct",
        "covered_pixels",
        "frac_covered_pixels_over_3pct",
    ] {
        assert!(json["error"][key].is_number(), "error.{key}");
    }
    assert!(json["error"]["max_abs"].as_f64().unwrap() <= 2.0 / 255.0);
    assert_eq!(json["method"], "basic");
    assert_eq!(
        json["particles"].as_u64().unwrap() as usize,
        topocast::scenes::tsensor(topocast::scenes::DEFAULT_SEED)
            .particles
            .len()
    );
}

#[test]
fn sample_prints_one_line_per_point_and_none_outside() {
    let points = scratch("points.csv");
    std::fs::write(&points, "x,y,z\n0.0,-0.5,0.05\n5,5,5\n-0.3,0.05,0.05\n").unwrap();
    let mut outputs = Vec::new();
    for method in ["reference", "basic"] {
        let out = topocast()
            .args([
                "sample", "--scene", "tsensor", "--method", method, "--points",
            ])
            .arg(&points)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert_eq!(lines[1], "none");
        outputs.push(
            lines
                .iter()
                .map(|l| l.parse::<f64>().ok())
                .collect::<Vec<_>>(),
        );
    }
    for (a, b) in outputs[0].iter().zip(&outputs[1]) {
        match (a, b) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-4 * a.abs().max(1.0), "{a} vs {b}"),
            (None, None) => {}
            other => panic!("coverage differs: {other:?}"),
        }
    }
}

#[test]
fn input_csv_renders_and_bad_input_fails_clearly() {
    let csv = scratch("p.csv");
    std::fs::write(
        &csv,
        "x,y,z,h,temp\n0,0,0,0.5,1\n0.3,0,0,0.5,2\n0,0.3,0,0.5,3\n",
    )
    .unwrap();
    let png = scratch("p.png");
    let out = topocast()
        .args(["render", "--method", "basic", "--size", "32x24", "--input"])
        .arg(&csv)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(png.exists());

    let bad = scratch("bad.csv");
    std::fs::write(&bad, "x,y,z,h\n0,0,0,0.5\n1,oops,0,0.5\n").unwrap();
    let out = topocast()
        .args([
            "render",
            "--method",
            "reference",
            "--size",
            "8x8",
            "--input",
        ])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(":3:2:") && stderr.contains("'oops' is not a number"),
        "{stderr}"
    );

    let out = topocast()
        .args(["render", "--scene", "nowhere"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown scene 'nowhere'"));
}

#[test]
fn info_names_the_adapter() {
    let out = topocast().args(["info", "--json"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(json["subgroup_size"].as_u64().unwrap() >= 1);
    assert!(json["max_shared_memory_bytes"].as_u64().unwrap() >= 16384);
    assert!(!json["name"].as_str().unwrap().is_empty());
    let _ = common::gpu; // keep the shared helpers linked
}

#[test]
fn tree_reports_its_shape_and_stage_timings() {
    let stats = scratch("tree.json");
    let out = topocast()
        .args(["tree", "--scene", "fountain", "--stats"])
        .arg(&stats)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    for key in [
        "depth",
        "nodes_per_level",
        "leaf_nodes",
        "influence_entries",
        "lod_particles",
        "memory_bytes",
        "timings_ms",
    ] {
        assert!(json.get(key).is_some(), "tree stats lack '{key}': {json}");
    }
    for stage in [
        "bounds", "spread", "sort", "unique", "nodes", "lod", "total",
    ] {
        assert!(
            json["timings_ms"][stage].as_f64().unwrap() > 0.0,
            "timings_ms.{stage}"
        );
    }
    let per_level: u64 = json["nodes_per_level"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(per_level, json["nodes"].as_u64().unwrap());
    assert_eq!(
        json["nodes_per_level"].as_array().unwrap().len() as u64,
        json["depth"].as_u64().unwrap() + 1
    );
}

#[test]
fn sample_through_the_tree_matches_reference() {
    let points = scratch("tree-points.csv");
    std::fs::write(
        &points,
        "x,y,z\n0.0,-0.5,0.05\n5,5,5\n-0.3,0.05,0.05\n0.02,-0.9,0.03\n",
    )
    .unwrap();
    let run = |method: &str| -> Vec<Option<f64>> {
        let out = topocast()
            .args([
                "sample", "--scene", "tsensor", "--method", method, "--points",
            ])
            .arg(&points)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| l.parse::<f64>().ok())
            .collect()
    };
    let (reference, tc) = (run("reference"), run("tc"));
    assert_eq!(reference.len(), 4);
    assert_eq!(tc[1], None);
    for (a, b) in reference.iter().zip(&tc) {
        match (a, b) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-4 * a.abs().max(1.0), "{a} vs {b}"),
            (None, None) => {}
            other => panic!("coverage differs: {other:?}"),
        }
    }
}

#[test]
fn render_modes_reach_the_stats_and_basic_refuses_iso() {
    let png = scratch("iso.png");
    let stats = scratch("iso.json");
    let out = topocast()
        .args([
            "render", "--scene", "tsensor", "--method", "tc", "--mode", "iso", "--iso", "0.4",
            "--size", "48x36",
        ])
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
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(json["mode"], "iso");
    let iso = json["iso_value"].as_f64().unwrap();
    assert!((iso - 0.4).abs() < 1e-6, "{iso}");
    let out = topocast()
        .args([
            "render", "--scene", "tsensor", "--method", "basic", "--mode", "mixed", "--size",
            "48x36",
        ])
        .arg("--out")
        .arg(scratch("basic-mixed.png"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("dvr only"), "{stderr}");
}
