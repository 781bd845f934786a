//! `--periodic`: the images `ParticleSet::with_periodic_images` adds make
//! every path (the tree, the grid, the f64 reference, projections) agree
//! with an f64 brute force over minimum-image distances, and a periodic
//! projection of a uniform lattice has no edge artefact.

mod common;

use topocast::app::resample::{evaluate_lattice, grid_points, Sampler};
use topocast::data::field::ColumnKernel;
use topocast::render::projection::{
    project_reference, Axis, ColumnInputs, ColumnProjector, ColumnSums, ProjectionView, Weights,
};
use topocast::sim::scenes;
use topocast::{Interpolant, Kernel, ParticleSet};

const BOX: [f64; 6] = [-0.2, 0.8, 0.0, 1.0, 0.1, 1.1];

fn min_image(d: f64, len: f64) -> f64 {
    d - len * (d / len).round()
}

/// A set in BOX, some of it outside (wrapped by the images), h up to 0.18.
fn periodic_set() -> ParticleSet {
    let mut set = scenes::random_set(1500, 0.1, 0.18, 5);
    for p in set.positions.iter_mut() {
        // x in [-0.2, 0.8) shifted by a whole period for some, to test the wrap.
        p[0] = p[0] - 0.2 + if p[1] > 0.9 { 1.0 } else { 0.0 };
        p[2] += 0.1;
    }
    set
}

#[test]
fn slices_and_grids_in_a_periodic_box_match_the_minimum_image_brute_force() {
    let set = periodic_set();
    let values = set.field("value").unwrap().to_vec();
    let images = set.with_periodic_images(BOX, [true; 3]).unwrap();
    assert!(images.len() > set.len());
    let image_values = images.field("value").unwrap().to_vec();
    // Points inside the box, on all its faces too.
    let points = grid_points(BOX, [9, 7, 8]);
    let kernel = Kernel::WendlandC2;
    let len = [0, 1, 2].map(|a| BOX[2 * a + 1] - BOX[2 * a]);
    let brute: Vec<f64> = points
        .iter()
        .map(|x| {
            let (mut num, mut den) = (0.0, 0.0);
            for (i, p) in set.positions.iter().enumerate() {
                let r2: f64 = (0..3)
                    .map(|a| min_image(x[a] as f64 - p[a] as f64, len[a]).powi(2))
                    .sum();
                let w = kernel.weight(r2.sqrt(), set.support[i] as f64);
                num += w * values[i] as f64;
                den += w;
            }
            assert!(den > 0.0, "every point of a periodic box is covered");
            num / den
        })
        .collect();
    let ctx = common::gpu();
    let scale = values.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
    let lattice = topocast::render::lattice::Lattice::cells(BOX, [9, 7, 8]);
    for sampler in [
        Sampler::Reference,
        Sampler::Bricks,
        Sampler::Tc,
        Sampler::Basic,
    ] {
        let got = evaluate_lattice(
            sampler,
            Some(&ctx),
            &images,
            &image_values,
            &lattice,
            &points,
            kernel,
            Interpolant::Shepard,
            8,
        )
        .unwrap();
        for (i, (g, b)) in got.field.iter().zip(&brute).enumerate() {
            let g = g.unwrap_or_else(|| panic!("{sampler:?}: point {i} uncovered"));
            assert!(
                (g - b).abs() <= 1e-5 * scale,
                "{sampler:?}: point {i} {:?}: {g} against the brute force's {b}",
                points[i]
            );
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn periodic_projections_match_the_minimum_image_brute_force() {
    let set = periodic_set();
    let kernel = Kernel::CubicSpline;
    let column = ColumnKernel::new(kernel);
    let axis = Axis::Y;
    let (u, v) = axis.image_axes();
    let mut periodic = [true; 3];
    periodic[axis.index()] = false;
    let images = set.with_periodic_images(BOX, periodic).unwrap();
    let view = ProjectionView {
        axis,
        window: [BOX[2 * u], BOX[2 * u + 1], BOX[2 * v], BOX[2 * v + 1]],
        width: 37,
        height: 29,
    };
    let inputs = ColumnInputs::new(&images, None, Weights::Unit).unwrap();
    let cpu = project_reference(&images, &inputs, kernel, &view);
    let ctx = common::gpu();
    let (gpu, _) = ColumnProjector::new(&ctx)
        .unwrap()
        .project(&ctx, &images, &inputs, kernel, &view)
        .unwrap();
    let gpu = ColumnSums::from_gpu(&gpu);
    let (lu, lv) = (BOX[2 * u + 1] - BOX[2 * u], BOX[2 * v + 1] - BOX[2 * v]);
    let (dx, dy) = (lu / 37.0, lv / 29.0);
    let mut peak = 0f64;
    let brute: Vec<f64> = (0..29 * 37)
        .map(|k| {
            let (i, j) = (k % 37, k / 37);
            let (cx, cy) = (
                BOX[2 * u] + (i as f64 + 0.5) * dx,
                BOX[2 * v] + (j as f64 + 0.5) * dy,
            );
            let s: f64 = set
                .positions
                .iter()
                .zip(&set.support)
                .map(|(p, h)| {
                    let ru = min_image(cx - p[u] as f64, lu);
                    let rv = min_image(cy - p[v] as f64, lv);
                    column.weight(ru * ru + rv * rv, *h as f64)
                })
                .sum();
            peak = peak.max(s);
            s
        })
        .collect();
    for (k, b) in brute.iter().enumerate() {
        for (what, got) in [("reference", cpu.numerator[k]), ("gpu", gpu.numerator[k])] {
            assert!(
                (got - b).abs() <= 1e-5 * peak,
                "{what}: pixel {k}: {got} against the brute force's {b}"
            );
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_periodic_lattice_projects_the_same_at_its_edges_as_inside() {
    // A cubic lattice filling the unit box, 4 pixels per lattice step: the
    // periodic surface density repeats every 4 pixels, at the edges as
    // inside; without images the edges fall.
    let n = 12;
    let mut set = ParticleSet::default();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                set.positions
                    .push([i, j, k].map(|c| (c as f32 + 0.5) / n as f32));
                set.support.push(2.5 / n as f32);
            }
        }
    }
    let bounds = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0];
    let side = 4 * n as u32;
    let view = ProjectionView {
        axis: Axis::Z,
        window: [0.0, 1.0, 0.0, 1.0],
        width: side,
        height: side,
    };
    let kernel = Kernel::WendlandC2;
    // The largest change under a shift by one lattice step, over the peak.
    let shift_change = |set: &ParticleSet| {
        let inputs = ColumnInputs::new(set, None, Weights::Unit).unwrap();
        let s = project_reference(set, &inputs, kernel, &view).numerator;
        let w = side as usize;
        let peak = s.iter().cloned().fold(0f64, f64::max);
        let worst = (0..w * w)
            .map(|k| (s[k] - s[(k / w) * w + (k % w + 4) % w]).abs())
            .fold(0f64, f64::max);
        worst / peak
    };
    let open = shift_change(&set);
    let periodic = shift_change(
        &set.with_periodic_images(bounds, [true, true, false])
            .unwrap(),
    );
    assert!(open > 0.3, "without images the edges should fall: {open}");
    assert!(
        periodic < 1e-6,
        "the periodic projection changes by {periodic} under a lattice step"
    );
}

#[test]
fn supports_of_half_the_box_are_refused() {
    let mut set = ParticleSet::default();
    set.positions.push([0.5, 0.5, 0.5]);
    set.support.push(0.5);
    let err = set
        .with_periodic_images([0.0, 1.0, 0.0, 1.0, 0.0, 1.0], [true; 3])
        .unwrap_err();
    assert!(err.to_string().contains("half the periodic box"), "{err}");
}

#[test]
fn periodic_runs_from_the_command_line_and_asks_for_a_box() {
    let bin = env!("CARGO_BIN_EXE_topocast");
    let dir = std::env::temp_dir().join(format!("topocast-periodic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let png = dir.join("r.png");
    let out = run(&[
        "render",
        "--random",
        "2000",
        "--size",
        "64x48",
        "--periodic",
        "--box",
        "0,1,0,1,0,1",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let npy = dir.join("p.npy");
    let out = run(&[
        "project",
        "--random",
        "2000",
        "--axis",
        "x",
        "--size",
        "32x32",
        "--periodic",
        "--box",
        "0,1,0,1,0,1",
        "--values",
        npy.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // bench too: a CSV of particles in the unit box.
    let csv = dir.join("box.csv");
    let mut text = String::from("x,y,z,h,value\n");
    for i in 0..600u32 {
        let f = |k: u32| (i.wrapping_mul(7919).wrapping_add(k * 104729) % 1000) as f32 / 1000.0;
        text += &format!("{},{},{},0.15,{}\n", f(1), f(2), f(3), f(4));
    }
    std::fs::write(&csv, text).unwrap();
    let bench_dir = dir.join("bench");
    let out = run(&[
        "bench",
        "--inputs",
        csv.to_str().unwrap(),
        "--periodic",
        "--box",
        "0,1,0,1,0,1",
        "--size",
        "32x24",
        "--runs",
        "1",
        "--warmup",
        "0",
        "--no-tradeoff",
        "--no-scaling",
        "--no-slab-sweep",
        "--methods",
        "tc",
        "--out-dir",
        bench_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let results = std::fs::read_to_string(bench_dir.join("results.json")).unwrap();
    // The images joined the 600 particles.
    let particles: usize = results
        .split("\"particles\": ")
        .nth(1)
        .and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(particles > 600, "{particles} particles");
    let out = run(&[
        "slice",
        "--random",
        "2000",
        "--axis",
        "z",
        "--at",
        "0.5",
        "--periodic",
        "--values",
        npy.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("give --box"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
