//! `mpirun -np N topocast render` (feature `mpi`, src/app/ranks.rs): the
//! image across 2 and 4 ranks equals the single process's (RMSE at most 1e-6
//! in linear premultiplied RGBA, the PNGs within one 8-bit step, the same
//! fallbacks), and a rank whose device fails ends the run with its error on
//! rank 0 and no image.
//!
//! The test command builds the `mpi` binary itself (into `mpi/` beside this
//! test's target directory), so `cargo test --release` covers the feature
//! on a machine that `scripts/setup.sh --mpi` set up. Without Open MPI
//! (`mpirun`, `mpicc`) the tests print why and pass.
//!
//! The renders are 320x240: enough rays that some reach the early-termination
//! opacity within a rounding of it, which the continuous cut
//! (`approach_opaque`) must absorb. A plain threshold let one such ray of the
//! random set take one more sample across ranks than in one process and lift
//! the RMSE to 1.9e-6.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The mpi-enabled binary, built once; `None` (with the reason printed)
/// where this machine has no Open MPI.
fn mpi_binary() -> Option<&'static Path> {
    static BINARY: OnceLock<Option<PathBuf>> = OnceLock::new();
    BINARY
        .get_or_init(|| {
            for tool in ["mpirun", "mpicc"] {
                if Command::new(tool).arg("--version").output().is_err() {
                    println!(
                        "skipped: no `{tool}` on this machine (scripts/setup.sh --mpi installs Open MPI)"
                    );
                    return None;
                }
            }
            // target/release/topocast -> target/mpi
            let bin = PathBuf::from(env!("CARGO_BIN_EXE_topocast"));
            let target = bin.parent()?.parent()?.join("mpi");
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let out = Command::new(cargo)
                .args(["build", "--release", "--features", "mpi", "--bin", "topocast"])
                .arg("--target-dir")
                .arg(&target)
                .current_dir(env!("CARGO_MANIFEST_DIR"))
                .output()
                .expect("cargo runs");
            assert!(
                out.status.success(),
                "the mpi build failed:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
            Some(target.join("release").join("topocast"))
        })
        .as_deref()
}

struct Run {
    linear: Vec<f32>,
    png: image::RgbaImage,
    fallbacks: Vec<String>,
    stats: serde_json::Value,
}

fn read_npy(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize + 10;
    bytemuck::pod_collect_to_vec(&bytes[header..])
}

/// `topocast render` of `subject` on `ranks` ranks (1: no mpirun).
fn render(bin: &Path, subject: &[&str], ranks: usize, name: &str) -> Run {
    // One folder per subject: the tests run in parallel threads of one
    // process, and two subjects' runs of the same name ("one", "ranks2")
    // would write the same files.
    let subject_name: String = subject
        .join("-")
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let dir = std::env::temp_dir().join(format!(
        "topocast-mpi-{}-{subject_name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let (png, npy, json) = (
        dir.join(format!("{name}.png")),
        dir.join(format!("{name}.npy")),
        dir.join(format!("{name}.json")),
    );
    let mut cmd = if ranks > 1 {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "--oversubscribe", "-np"])
            .arg(ranks.to_string())
            .args(["-x", "TOPOCAST_VALIDATION"])
            .arg(bin);
        c
    } else {
        Command::new(bin)
    };
    let out = cmd
        .env("TOPOCAST_VALIDATION", "sync")
        .arg("render")
        .args(subject)
        .args(["--size", "320x240", "--method", "tc", "--tolerance", "0"])
        .arg("--out")
        .arg(&png)
        .arg("--linear")
        .arg(&npy)
        .arg("--stats")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{subject:?} on {ranks} ranks: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // A fallback's kind: without its rank and its counts, which the ranks split.
    // Notes marked "(exact)" (a subgroup paused and resumed a slab from its
    // partial sums) tell how the passes were scheduled, which follows each
    // rank's tree, and change no pixel: only approximations must agree.
    let fallbacks = stats["fallbacks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| !f.as_str().unwrap().ends_with("(exact)"))
        .map(|f| {
            let f = f.as_str().unwrap();
            let f = f
                .split_once(": ")
                .filter(|(r, _)| r.starts_with("rank "))
                .map_or(f, |(_, t)| t);
            f.chars()
                .filter(|c| !c.is_ascii_digit())
                .collect::<String>()
        })
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    Run {
        linear: read_npy(&npy),
        png: image::open(&png).unwrap().to_rgba8(),
        fallbacks,
        stats,
    }
}

fn equal_across_ranks(subject: &[&str]) {
    let Some(bin) = mpi_binary() else { return };
    let one = render(bin, subject, 1, "one");
    assert!(
        one.linear.iter().any(|&v| v > 0.01),
        "{subject:?}: an empty image"
    );
    for ranks in [2, 4] {
        let many = render(bin, subject, ranks, &format!("ranks{ranks}"));
        let n = one.linear.len();
        assert_eq!(many.linear.len(), n);
        let rmse = (one
            .linear
            .iter()
            .zip(&many.linear)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        assert!(rmse <= 1e-6, "{subject:?} on {ranks} ranks: RMSE {rmse:e}");
        let step = one
            .png
            .as_raw()
            .iter()
            .zip(many.png.as_raw())
            .map(|(a, b)| (*a as i32 - *b as i32).abs())
            .max()
            .unwrap_or(0);
        assert!(
            step <= 1,
            "{subject:?} on {ranks} ranks: PNGs {step} steps apart"
        );
        assert_eq!(
            one.fallbacks, many.fallbacks,
            "{subject:?} on {ranks} ranks"
        );
        // Per-rank stats: every rank, its times and bytes.
        let per_rank = many.stats["ranks"].as_array().unwrap();
        assert_eq!(per_rank.len(), ranks);
        for (r, s) in per_rank.iter().enumerate() {
            assert_eq!(s["rank"], r);
            for key in ["build_ms", "cast_ms", "wait_ms", "composite_ms"] {
                assert!(s[key].as_f64().is_some(), "rank {r}: {key}");
            }
            assert!(
                s["bytes_sent"].as_u64().unwrap() > 0,
                "rank {r} sent nothing"
            );
            assert!(s["ghosts"].as_u64().unwrap() > 0);
        }
        // No rank held every particle.
        let total = one.stats["particles"].as_u64().unwrap();
        assert!(per_rank
            .iter()
            .all(|s| s["particles"].as_u64().unwrap() < total));
    }
}

#[test]
fn dam_across_ranks_equals_one_process() {
    equal_across_ranks(&["--scene", "dam"]);
}

#[test]
fn a_million_random_particles_across_ranks_equal_one_process() {
    equal_across_ranks(&["--random", "1000000"]);
}

#[test]
fn a_failed_rank_ends_the_run_with_its_error_and_no_image() {
    let Some(bin) = mpi_binary() else { return };
    let png = std::env::temp_dir().join(format!("topocast-mpi-failed-{}.png", std::process::id()));
    let _ = std::fs::remove_file(&png);
    for (ranks, failing) in [(2, 1), (4, 2), (4, 0)] {
        let out = Command::new("mpirun")
            .args(["--allow-run-as-root", "--oversubscribe", "-np"])
            .arg(ranks.to_string())
            .args(["-x", "TOPOCAST_FAIL_RANK"])
            .arg(bin)
            .env("TOPOCAST_FAIL_RANK", failing.to_string())
            .args(["render", "--scene", "dam", "--size", "64x48", "--out"])
            .arg(&png)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success(),
            "{ranks} ranks, rank {failing} failing"
        );
        assert!(
            stderr.contains(&format!("rank {failing}: the device was lost")),
            "{ranks} ranks, rank {failing} failing: {stderr}"
        );
        assert!(!png.exists(), "a partial image was written");
    }
}
