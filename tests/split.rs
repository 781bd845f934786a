//! A set too large for one octree's storage-buffer bindings
//! (src/octree/split.rs): tc splits it into k-d chunks, each its own tree,
//! and renders, samples and reports it as a whole. The device's limit is
//! lowered (`TOPOCAST_MAX_STORAGE_BUFFER_RANGE`, 4 MiB) so that 3 x 10^5
//! particles need the split, as 2 x 10^7 do at lavapipe's 128 MiB.

use std::process::Command;

const LIMIT: &str = "4194304";

fn topocast(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_topocast"))
        .env("TOPOCAST_MAX_STORAGE_BUFFER_RANGE", LIMIT)
        .env("TOPOCAST_VALIDATION", "sync")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("topocast-split-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_split_render_matches_the_reference() {
    let stats = dir().join("render.json");
    topocast(&[
        "render",
        "--random",
        "300000",
        "--size",
        "96x72",
        "--method",
        "tc",
        "--compare-to",
        "reference",
        "--out",
        dir().join("render.png").to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    let fallbacks: Vec<&str> = json["fallbacks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert!(
        fallbacks
            .iter()
            .any(|f| f.contains("split into") && f.contains("k-d chunks")),
        "{fallbacks:?}"
    );
    // Exact, as an unsplit tc --tolerance 0 render is (f32 rounding).
    let e = &json["error"];
    assert!(e["covered_pixels"].as_u64().unwrap() > 100, "{e}");
    assert!(
        e["max_abs"].as_f64().unwrap() < 1e-4 && e["rmse"].as_f64().unwrap() < 1e-5,
        "{e}"
    );
}

#[test]
fn split_samples_match_the_reference_and_the_tree_reports_its_chunks() {
    // Points inside the set, some near chunk borders by chance, some outside.
    let mut csv = String::from("x,y,z\n");
    let mut state = 7u64;
    for _ in 0..300 {
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 * 1.2 - 0.1
        };
        csv.push_str(&format!("{},{},{}\n", next(), next(), next()));
    }
    let points = dir().join("points.csv");
    std::fs::write(&points, csv).unwrap();
    let run = |method: &str| -> Vec<Option<f64>> {
        let out = topocast(&[
            "sample",
            "--random",
            "300000",
            "--points",
            points.to_str().unwrap(),
            "--method",
            method,
        ]);
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.trim().parse().ok())
            .collect()
    };
    let (tc, truth) = (run("tc"), run("reference"));
    assert_eq!(tc.len(), 300);
    let mut covered = 0;
    for (i, (a, b)) in tc.iter().zip(&truth).enumerate() {
        match (a, b) {
            (Some(a), Some(b)) => {
                covered += 1;
                assert!(
                    (a - b).abs() <= 1e-5 * b.abs().max(1e-3),
                    "point {i}: tc {a}, reference {b}"
                );
            }
            (None, None) => {}
            _ => panic!("point {i}: tc {a:?}, reference {b:?}"),
        }
    }
    assert!(covered > 150, "{covered} covered points");

    let stats = dir().join("tree.json");
    topocast(&[
        "tree",
        "--random",
        "300000",
        "--stats",
        stats.to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    let chunks = json["chunks"].as_u64().unwrap();
    assert!(chunks >= 2, "{json}");
    assert_eq!(
        json["chunk_particles"].as_array().unwrap().len() as u64,
        chunks
    );
    assert!(json["ghosts"].as_u64().unwrap() > 0);
    assert!(
        json["memory_bytes"].as_u64().unwrap() <= json["memory_bytes_all_chunks"].as_u64().unwrap()
    );
}
