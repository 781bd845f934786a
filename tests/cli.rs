//! The command line: the names, flags and JSON keys other issues rely on.

mod common;

use std::process::Command;

fn topocast() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_topocast"));
    if std::env::var_os("TOPOCAST_VALIDATION").is_none() && common_layer_installed() {
        c.env("TOPOCAST_VALIDATION", "sync");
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
        topocast::sim::scenes::tsensor(topocast::sim::scenes::DEFAULT_SEED)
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

    // An error tolerance is a share of 0 or more: a negative one or NaN is
    // refused before anything renders, not taken as "no LOD".
    for bad in ["-0.1", "nan", "three"] {
        let out = topocast()
            .args(["render", "--scene", "dam", "--tolerance", bad])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--tolerance {bad}: {stderr}");
        assert!(
            stderr.contains("is no tolerance"),
            "--tolerance {bad}: {stderr}"
        );
    }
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
    assert!(stderr.contains("dvr and mip only"), "{stderr}");
}

/// Runs topocast with `args`, asserts it succeeded and parses its stdout as JSON.
fn run_json(args: &[&str]) -> serde_json::Value {
    let out = topocast().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "topocast {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("topocast {args:?}: stdout is not JSON ({e})"))
}

#[test]
fn occupancy_model_gives_the_papers_figures() {
    // Section 7.3: tc on a GTX 280 (64 threads, 45 registers, ~1900 bytes) runs
    // at 31.3 %; basic (32 registers, no shared memory) at 50 %, limited by 8 blocks.
    let tc = run_json(&[
        "occupancy",
        "--model",
        "gtx280",
        "--threads",
        "64",
        "--registers",
        "45",
        "--shared-bytes",
        "1900",
        "--json",
    ]);
    assert_eq!(tc["occupancy"].as_f64(), Some(0.3125), "{tc}");
    assert_eq!(tc["limited_by"], "registers");
    let basic = run_json(&[
        "occupancy",
        "--model",
        "gtx280",
        "--threads",
        "64",
        "--registers",
        "32",
        "--shared-bytes",
        "0",
        "--json",
    ]);
    assert_eq!(basic["occupancy"].as_f64(), Some(0.5), "{basic}");
    assert_eq!(basic["limited_by"], "blocks");
    let bad = topocast()
        .args(["occupancy", "--model", "gtx9000", "--threads", "64"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("gtx280"));
}

#[test]
fn tc_occupancy_with_the_papers_registers_matches_section_7_3() {
    // tc's real shared memory with the paper's 45 registers: 31.25 % on a GTX 280
    // (limited by registers, as the paper's), at least half on an H100.
    let report = run_json(&["occupancy", "--registers", "45", "--json"]);
    let tc = report["pipelines"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "raycast/tc")
        .unwrap()
        .clone();
    let model = |name: &str| {
        tc["models"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["model"] == name)
            .and_then(|m| m["occupancy"]["occupancy"].as_f64())
            .unwrap_or_else(|| panic!("no {name} model for tc: {tc}"))
    };
    assert_eq!(model("gtx280"), 0.3125, "{tc}");
    assert!(model("h100") >= 0.5, "{tc}");
}

#[test]
fn occupancy_reports_every_pipeline_with_its_declared_shared_memory() {
    let report = run_json(&["occupancy", "--json"]);
    let pipelines = report["pipelines"].as_array().unwrap();
    for shader in topocast::gpu::shaders::SHADERS {
        let p = pipelines
            .iter()
            .find(|p| p["name"] == shader.name)
            .unwrap_or_else(|| panic!("{} missing from the report", shader.name));
        assert_eq!(
            p["shared_bytes"].as_u64(),
            Some(shader.shared_bytes as u64),
            "{}",
            shader.name
        );
        let declared: u64 = p["shared_variables"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v[1].as_u64().unwrap())
            .sum();
        assert_eq!(declared, shader.shared_bytes as u64, "{}", shader.name);
        assert_eq!(p["models"].as_array().unwrap().len(), 4);
    }
    // tc's slab cache: the weighted sums of 8x8x3 samples, 2 x 768 bytes (section 7.3).
    let tc = pipelines
        .iter()
        .find(|p| p["name"] == "raycast/tc")
        .unwrap();
    let var = |name: &str| {
        tc["shared_variables"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v[0] == name)
            .and_then(|v| v[1].as_u64())
            .unwrap_or_else(|| panic!("no shared {name} in tc"))
    };
    assert_eq!(var("slab_num") + var("slab_den"), 2 * 768);
    // As tc builds it: one 8x8 packet per workgroup.
    assert_eq!(tc["threads"].as_u64(), Some(64));
    // scan/scan_blocks declares 128 uvec4 subgroup totals and the workgroup total.
    let scan = pipelines
        .iter()
        .find(|p| p["name"] == "scan/scan_blocks")
        .unwrap();
    assert_eq!(scan["shared_bytes"].as_u64(), Some(129 * 16));
    // The tc variants of Table 1 are listed too; the node cache and key stack
    // are in registers, so no variant needs more shared memory than tc.
    let no_ic = pipelines
        .iter()
        .find(|p| p["name"] == "raycast/tc --no-influence-cache")
        .unwrap();
    assert_eq!(no_ic["shared_bytes"], tc["shared_bytes"]);
    // Section 7.3's budget: at most 2048 bytes, itemised, the items summing to it.
    let shared = tc["shared_bytes"].as_u64().unwrap();
    assert!(shared <= 2048, "tc declares {shared} shared bytes");
    let items = tc["shared_items"].as_array().unwrap();
    let itemised: u64 = items.iter().map(|i| i["bytes"].as_u64().unwrap()).sum();
    assert_eq!(itemised, shared, "{items:?}");
    assert!(items
        .iter()
        .any(|i| i["item"].as_str().unwrap().starts_with("slab cache")
            && i["bytes"].as_u64() == Some(1536)));
    let note = report["registers_source"].as_str().unwrap();
    if !topocast::Context::new()
        .unwrap()
        .info()
        .pipeline_executable_properties
    {
        assert!(note.contains("not reported by this driver"), "{note}");
    }
}

#[test]
fn bench_writes_results_table_and_both_charts() {
    let dir = scratch("bench");
    let dir_s = dir.to_str().unwrap();
    let out = topocast()
        .args([
            "bench",
            "--scenes",
            "fountain",
            "--size",
            "48x36",
            "--runs",
            "1",
            "--warmup",
            "0",
            "--camera-distances",
            "1,4",
            "--scaling-particles",
            "2000,8000",
            "--scaling-sizes",
            "32x24,64x48",
            "--slab-edges",
            "4,16",
            "--slab-slices",
            "1,3",
            // The views turned: bench takes render's camera flags.
            "--azimuth",
            "40",
            "--out-dir",
            dir_s,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "results.json",
        "table.md",
        "speed-vs-accuracy.png",
        "scaling.png",
    ] {
        let len = std::fs::metadata(dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 100, "{f} missing or empty");
    }
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    for d in [1.0, 4.0] {
        for m in [
            "reference",
            "basic",
            "tc",
            "tc --no-node-cache",
            "tc --no-influence-cache",
            "tc --no-slab-cache",
            "tc --no-lod",
        ] {
            let row = rows
                .iter()
                .find(|x| x["scene"] == "fountain" && x["method"] == m && x["camera_distance"] == d)
                .unwrap_or_else(|| panic!("no row for {m} at {d}x"));
            assert!(row["median_ms"].as_f64().unwrap() > 0.0, "{m}");
            assert!(row["error"]["rmse"].is_number(), "{m}");
        }
    }
    // Exact methods agree with the reference; the sweep and scaling points carry errors too.
    let tc = rows.iter().find(|x| x["method"] == "tc --no-lod").unwrap();
    assert!(tc["error"]["max_abs"].as_f64().unwrap() <= 2.0 / 255.0);
    // The tolerance curve, the LOD biases and the steps.
    let tradeoff = r["tradeoff"].as_array().unwrap();
    assert_eq!(tradeoff.len(), topocast::app::bench::TOLERANCES.len() + 6);
    assert_eq!(
        tradeoff
            .iter()
            .filter(|p| p["series"] == "tolerance")
            .count(),
        topocast::app::bench::TOLERANCES.len()
    );
    // Each sweep point names its image: the exact curve's end and a coarser
    // step render different images.
    let digest = |m: &str| {
        tradeoff.iter().find(|p| p["method"] == m).unwrap()["image_digest"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert_eq!(digest("tc --tolerance 0").len(), 16);
    assert_ne!(digest("tc --tolerance 0"), digest("tc, step x2"));
    assert_eq!(r["scaling"].as_array().unwrap().len(), 8);
    assert!(r["scaling"]
        .as_array()
        .unwrap()
        .iter()
        .all(|p| p["error"]["rmse"].is_number()));
    // Slab sweep: shared bytes as reflected for each shape; 16x16 packets do not fit lavapipe's 32 KiB.
    let sweep = r["slab_sweep"].as_array().unwrap();
    assert_eq!(sweep.len(), 4);
    let tc_shader = topocast::gpu::shaders::find("raycast/tc").unwrap();
    for p in sweep {
        let shape = topocast::render::tc::SlabShape {
            edge: p["edge"].as_u64().unwrap() as u32,
            slices: p["slices"].as_u64().unwrap() as u32,
        };
        let spec = topocast::render::tc::specialization(
            shape,
            &Default::default(),
            topocast::render::RenderMode::Dvr,
        );
        let reflected = tc_shader.reflect_with(&spec).unwrap().shared_bytes as u64;
        assert_eq!(p["shared_bytes"].as_u64(), Some(reflected));
        let fits = p["fits_device"].as_bool().unwrap();
        assert_eq!(fits, p["cast"].is_object(), "{p}");
        if fits {
            assert!(p["error"]["rmse"].is_number(), "{p}");
        } else {
            assert!(p["note"].as_str().unwrap().contains("does not fit"), "{p}");
        }
    }
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        table.contains("| fountain (paper) | 512 | 60k | 6k |"),
        "{table}"
    );
    // The charts can be drawn again from results.json alone.
    for f in ["speed-vs-accuracy.png", "scaling.png", "slab-sweep.png"] {
        std::fs::remove_file(dir.join(f)).unwrap();
    }
    let replot = topocast()
        .args(["bench", "--replot", dir_s])
        .output()
        .unwrap();
    assert!(
        replot.status.success(),
        "{}",
        String::from_utf8_lossy(&replot.stderr)
    );
    for f in ["speed-vs-accuracy.png", "scaling.png", "slab-sweep.png"] {
        assert!(dir.join(f).exists(), "{f} not redrawn");
    }
}

#[test]
fn simulate_writes_numbered_frames_and_frames_json() {
    let dir = scratch("sim");
    let _ = std::fs::remove_dir_all(&dir);
    let out = topocast()
        .args([
            "simulate",
            "--scene",
            "dam",
            "--coarsen",
            "3",
            "--steps",
            "40",
            "--render-every",
            "20",
            "--size",
            "64x48",
            "--save-particles",
            "--out-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("frames.json")).unwrap()).unwrap();
    let frames = json["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 2);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f["frame"], k as u64 + 1);
        assert_eq!(f["step"], 20 * (k as u64 + 1));
        for key in ["simulate", "tree", "cast"] {
            assert!(f[key].as_f64().unwrap() > 0.0, "frames[{k}].{key}");
        }
        assert!(f["particles"].as_u64().unwrap() > 0);
        assert_eq!(f["lost"], 0);
    }
    assert!(dir.join("frame_0001.tpcs").exists());
    // The saved frames play back as a numbered sequence.
    let out = topocast()
        .args([
            "render",
            "--field",
            "concentration",
            "--size",
            "32x24",
            "--method",
            "tc",
            "--input",
        ])
        .arg(dir.join("frame_%04d.tpcs"))
        .arg("--out")
        .arg(dir.join("replay_%d.png"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("replay_1.png").exists() && dir.join("replay_2.png").exists());
    let a = std::fs::read(dir.join("frame_0001.png")).unwrap();
    let b = std::fs::read(dir.join("frame_0002.png")).unwrap();
    assert_ne!(a, b, "the fluid moves between frames");

    // The basic method renders from the same buffers (grid build instead of the octree).
    let basic = scratch("sim-basic");
    let out = topocast()
        .args([
            "simulate",
            "--scene",
            "tsensor",
            "--coarsen",
            "3",
            "--steps",
            "10",
            "--render-every",
            "10",
            "--size",
            "32x24",
            "--method",
            "basic",
            "--out-dir",
        ])
        .arg(&basic)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(basic.join("frames.json")).unwrap()).unwrap();
    assert_eq!(json["method"], "basic");
    assert!(json["frames"][0]["tree"].as_f64().unwrap() > 0.0);
    assert!(basic.join("frame_0001.png").exists());

    // An unstable time step stops with the step named, and frames.json says so.
    let bad = scratch("sim-bad");
    let out = topocast()
        .args([
            "simulate",
            "--scene",
            "dam",
            "--coarsen",
            "4",
            "--steps",
            "4",
            "--render-every",
            "2",
            "--size",
            "32x24",
            "--dt",
            "0.5",
            "--out-dir",
        ])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unstable at step 1"), "{err}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(bad.join("frames.json")).unwrap()).unwrap();
    assert!(json["error"].as_str().unwrap().contains("step 1"));
}

#[test]
fn time_simulates_a_scene_before_rendering() {
    let still = scratch("t0.png");
    let moved = scratch("t1.png");
    for (time, png) in [("0", &still), ("0.03", &moved)] {
        let out = topocast()
            .args([
                "render", "--scene", "tsensor", "--method", "tc", "--size", "64x48", "--time",
                time, "--out",
            ])
            .arg(png)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_ne!(
        std::fs::read(&still).unwrap(),
        std::fs::read(&moved).unwrap()
    );
    let out = topocast()
        .args(["tree", "--random", "100", "--time", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--scene"));
}

/// `topocast view` under Xvfb (installed by scripts/setup.sh): the window
/// presents frames of the playing simulation and saves the last one.
#[test]
fn view_under_xvfb_takes_a_screenshot() {
    let shot = scratch("view.png");
    let _ = std::fs::remove_file(&shot);
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x720x24"])
        .arg(env!("CARGO_BIN_EXE_topocast"))
        .args([
            "view",
            "--scene",
            "tsensor",
            "--size",
            "160x120",
            "--play",
            "--frames",
            "3",
            "--screenshot",
        ])
        .arg(&shot)
        .env(
            "TOPOCAST_VALIDATION",
            if common_layer_installed() {
                "sync"
            } else {
                "0"
            },
        )
        .output()
        .expect("xvfb-run (apt-get install xvfb xauth; scripts/setup.sh installs it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let image = image::open(&shot).unwrap().to_rgba8();
    // The window: the image and the two-line readout strip above it.
    assert_eq!(image.dimensions(), (160, 120 + 36));
    let background = image.get_pixel(80, 150).0;
    let fluid = image
        .pixels()
        .filter(|p| (0..3).any(|c| (p.0[c] as i32 - background[c] as i32).abs() > 40))
        .count();
    assert!(fluid > 500, "{fluid} pixels differ from the background");

    // A numbered sequence plays too (frames saved by simulate).
    let dir = scratch("view-seq");
    let _ = std::fs::remove_dir_all(&dir);
    let out = topocast()
        .args([
            "simulate",
            "--scene",
            "dam",
            "--coarsen",
            "4",
            "--steps",
            "4",
            "--render-every",
            "2",
            "--size",
            "16x12",
            "--save-particles",
            "--out-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x720x24"])
        .arg(env!("CARGO_BIN_EXE_topocast"))
        .args([
            "view",
            "--field",
            "concentration",
            "--size",
            "96x72",
            "--play",
            "--frames",
            "3",
            "--input",
        ])
        .arg(dir.join("frame_%04d.tpcs"))
        .arg("--screenshot")
        .arg(dir.join("shot.png"))
        .env(
            "TOPOCAST_VALIDATION",
            if common_layer_installed() {
                "sync"
            } else {
                "0"
            },
        )
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        image::open(dir.join("shot.png"))
            .unwrap()
            .to_rgba8()
            .dimensions(),
        (96, 72 + 36)
    );
}

#[test]
fn vtk_and_bgeo_twins_render_identical_images() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/splishsplash-dam-fresh");
    let mut images = Vec::new();
    for ext in ["vtk", "bgeo"] {
        let png = scratch(&format!("twin-{ext}.png"));
        let out = topocast()
            .args([
                "render",
                "--support-radius",
                "0.1",
                "--field",
                "velocity",
                "--method",
                "tc",
                "--size",
                "96x72",
                "--input",
            ])
            .arg(dir.join(format!("ParticleData_Fluid_2.{ext}")))
            .arg("--out")
            .arg(&png)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        images.push(std::fs::read(&png).unwrap());
    }
    assert_eq!(images[0], images[1], "the VTK and bgeo renders differ");
}

#[test]
fn bench_takes_particle_files() {
    let dir = scratch("bench-inputs");
    let vtk = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/splishsplash-dam-fresh/ParticleData_Fluid_2.vtk");
    let out = topocast()
        .args([
            "bench",
            "--support-radius",
            "0.1",
            "--field",
            "velocity",
            "--size",
            "32x24",
            "--runs",
            "1",
            "--warmup",
            "0",
            "--no-tradeoff",
            "--no-scaling",
            "--no-slab-sweep",
            "--inputs",
        ])
        .arg(&vtk)
        .arg("--out-dir")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
    let rows = json["rows"].as_array().unwrap();
    assert!(
        rows.iter().all(|r| r["scene"] == "ParticleData_Fluid_2"),
        "only the file, no scene"
    );
    assert_eq!(rows.len(), 7, "reference, basic, tc and its four switches");
}

/// Two runs of the same command write byte-identical images (basic and tc),
/// with synchronization validation on and no message.
#[test]
fn two_runs_of_the_same_render_are_byte_identical() {
    for method in ["basic", "tc"] {
        let run = |k: u32| {
            let png = scratch(&format!("same-{method}-{k}.png"));
            let out = topocast()
                .args([
                    "render", "--scene", "tsensor", "--size", "96x72", "--method", method, "--out",
                ])
                .arg(&png)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(!String::from_utf8_lossy(&out.stderr).contains("validation"));
            std::fs::read(&png).unwrap()
        };
        assert_eq!(run(1), run(2), "{method}: two runs differ");
    }
}

/// docs/cli.md is the help of `topocast` and of every subcommand, so that
/// it cannot drift from the flags. `TOPOCAST_BLESS_CLI_DOCS=1` rewrites it.
#[test]
fn docs_cli_md_is_the_help_of_every_command() {
    let help = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_topocast"))
            .args(args)
            .output()
            .unwrap();
        assert!(out.status.success(), "topocast {args:?}");
        String::from_utf8(out.stdout).unwrap()
    };
    let top = help(&["--help"]);
    let commands: Vec<String> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect();
    assert!(
        commands.len() >= 9 && commands.iter().any(|c| c == "render"),
        "{commands:?}"
    );
    let mut md = String::from(
        "# The topocast command line\n\n\
         The help of `topocast` and of each command, as `--help` prints it.\n\
         Generated by `tests/cli.rs` (`TOPOCAST_BLESS_CLI_DOCS=1 cargo test --release --test cli docs_cli`);\n\
         the test fails when this file and the binary differ.\n\n",
    );
    md += &format!("## topocast\n\n```text\n{}```\n", top);
    for c in &commands {
        md += &format!(
            "\n## topocast {c}\n\n```text\n{}```\n",
            help(&[c, "--help"])
        );
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cli.md");
    if std::env::var_os("TOPOCAST_BLESS_CLI_DOCS").is_some() {
        std::fs::write(&path, &md).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == md,
        "docs/cli.md differs from the binary's help: run TOPOCAST_BLESS_CLI_DOCS=1 cargo test --release --test cli docs_cli"
    );
}

/// `--h-means smoothing-length` reads a file's h as a smoothing length: the
/// kernel's support factor (Wendland C4: 2) times it is the support, the
/// same render as the support written in the file; `--support-factor`
/// overrides the factor.
#[test]
fn h_means_smoothing_length_scales_the_support_by_the_kernels_factor() {
    let write = |name: &str, h: f32| {
        let path = scratch(name);
        let mut text = String::from("x,y,z,h,value\n");
        for i in 0..27 {
            let (a, b, c) = (i % 3, (i / 3) % 3, i / 9);
            text += &format!(
                "{},{},{},{h},{}\n",
                a as f32 * 0.1,
                b as f32 * 0.1,
                c as f32 * 0.1,
                i as f32 / 26.0
            );
        }
        std::fs::write(&path, text).unwrap();
        path
    };
    let small = write("hmeans-small.csv", 0.125);
    let large = write("hmeans-large.csv", 0.25);
    let render = |input: &std::path::Path, extra: &[&str], out: &str| {
        let out = scratch(out);
        let status = topocast()
            .args(["render", "--input"])
            .arg(input)
            .args([
                "--kernel",
                "wendland-c4",
                "--method",
                "reference",
                "--size",
                "48x36",
                "--linear",
            ])
            .arg(&out)
            .args(["--out"])
            .arg(scratch("hmeans.png"))
            .args(extra)
            .status()
            .unwrap();
        assert!(status.success(), "render {extra:?}");
        std::fs::read(out).unwrap()
    };
    let support = render(&large, &[], "hmeans-support.npy");
    let smoothing = render(
        &small,
        &["--h-means", "smoothing-length"],
        "hmeans-smoothing.npy",
    );
    let factor = render(&small, &["--support-factor", "2"], "hmeans-factor.npy");
    let plain = render(&small, &[], "hmeans-plain.npy");
    assert_eq!(
        support, smoothing,
        "h = 0.125 as a smoothing length is a support of 0.25"
    );
    assert_eq!(support, factor);
    assert_ne!(support, plain, "the factor changes the render");
}

#[test]
fn camera_colour_bar_background_domain_and_turntable() {
    let run = |args: &[&str]| {
        let out = topocast().args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let (a, b) = (scratch("orbit-a.png"), scratch("orbit-b.png"));
    let base = ["render", "--scene", "tsensor", "--size", "64x48"];
    // Two azimuths give two images; the same flags twice give the same bytes.
    run(&[
        &base[..],
        &[
            "--azimuth",
            "30",
            "--elevation",
            "10",
            "--out",
            a.to_str().unwrap(),
        ],
    ]
    .concat());
    run(&[
        &base[..],
        &[
            "--azimuth",
            "120",
            "--elevation",
            "10",
            "--out",
            b.to_str().unwrap(),
        ],
    ]
    .concat());
    assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // An explicit eye on the +x side equals azimuth 90 at the same distance.
    let eye = scratch("eye.png");
    run(&[
        &base[..],
        &[
            "--eye",
            "2,0.05,0",
            "--target",
            "0,0.05,0",
            "--fov",
            "40",
            "--out",
            eye.to_str().unwrap(),
        ],
    ]
    .concat());
    let orbit = scratch("orbit90.png");
    run(&[
        &base[..],
        &[
            "--eye",
            "0,0.05,2",
            "--target",
            "0,0.05,0",
            "--fov",
            "40",
            "--azimuth",
            "90",
            "--elevation",
            "0",
            "--out",
            orbit.to_str().unwrap(),
        ],
    ]
    .concat());
    let (ie, io) = (
        image::open(&eye).unwrap().to_rgba8(),
        image::open(&orbit).unwrap().to_rgba8(),
    );
    let worst = ie
        .pixels()
        .zip(io.pixels())
        .flat_map(|(p, q)| (0..4).map(move |k| (p[k] as i32 - q[k] as i32).abs()))
        .max()
        .unwrap();
    assert!(worst <= 1, "eye and orbit differ by {worst} steps");
    // The colour bar widens the image; transparent keeps alpha; the domain changes colours.
    let bar = scratch("bar.png");
    run(&[
        &base[..],
        &[
            "--colorbar",
            "--background",
            "transparent",
            "--domain",
            "0,2",
            "--out",
            bar.to_str().unwrap(),
        ],
    ]
    .concat());
    let img = image::open(&bar).unwrap().to_rgba8();
    assert!(img.width() > 64 && img.height() == 48);
    assert!(img.pixels().any(|p| p[3] == 0), "no transparent pixel");
    // A turntable of 3 frames, numbered.
    let pattern = scratch("turn_%02d.png");
    run(&[
        &base[..],
        &["--turntable", "3", "--out", pattern.to_str().unwrap()],
    ]
    .concat());
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|k| std::fs::read(scratch(&format!("turn_{k:02}.png"))).unwrap())
        .collect();
    assert_ne!(frames[0], frames[1]);
    assert!(!scratch("turn_03.png").exists());
    // An elevation of 90 or more is refused.
    let out = topocast()
        .args([&base[..], &["--elevation", "95"]].concat())
        .output()
        .unwrap();
    assert!(!out.status.success());
}

/// The bench's verdict on the tolerance curve: a point is dominated by a
/// tolerance as fast and as accurate, matched by one that renders the same
/// image (equal digests) at a cast the runs do not separate, and neither
/// otherwise; a different image at a near cast is no match.
#[test]
fn tolerance_dominance_matches_only_the_same_image() {
    use topocast::app::bench::{tolerance_dominance, SweepPoint};
    let point =
        |series: &str, method: &str, median: f64, min: f64, max: f64, rmse: f64, digest: &str| {
            serde_json::from_value::<SweepPoint>(serde_json::json!({
            "scene": "s", "series": series, "setting": 0.0, "method": method,
            "cast": {"median_ms": median, "min_ms": min, "max_ms": max},
            "total": {"median_ms": median, "min_ms": min, "max_ms": max},
            "error": {"rmse": rmse, "max_abs": rmse, "psnr_db": 0.0, "frac_pixels_over_3pct": 0.0,
                      "covered_pixels": 1, "frac_covered_pixels_over_3pct": 0.0},
            "image_digest": digest,
        }))
        .unwrap()
        };
    let points = [
        point("tolerance", "E 0", 100.0, 98.0, 104.0, 1e-7, "a"),
        point("tolerance", "E 1", 50.0, 49.0, 51.0, 1e-2, "b"),
        // The same image as E 0, a little faster in the median: matched.
        point("LOD bias", "bias 1", 99.0, 97.0, 101.0, 1e-7, "a"),
        // Slower and less accurate than E 1: dominated.
        point("LOD bias", "bias 3", 60.0, 59.0, 61.0, 5e-2, "c"),
        // Faster than E 0 and more accurate than E 1, another image: neither.
        point("step", "step x2", 80.0, 79.0, 81.0, 1e-3, "d"),
        // E 0's image but far faster than E 0's fastest run: neither.
        point("step", "odd", 70.0, 69.0, 71.0, 1e-7, "a"),
    ];
    let d = tolerance_dominance(&points);
    assert_eq!(d.len(), 1);
    assert_eq!((d[0].points, d[0].dominated), (4, 1));
    assert_eq!(d[0].matched, vec!["bias 1".to_string()]);
    assert_eq!(d[0].neither, vec!["step x2".to_string(), "odd".to_string()]);
}
