//! Shared test helpers: a validated GPU context and image dumps for failures.
#![allow(dead_code)]

use topocast::gpu::{ContextOptions, Validation};
use topocast::{Context, Image};

/// A context with core and synchronization validation whenever the layer is
/// installed (TOPOCAST_VALIDATION=1: core checks only; 0 or off: none).
pub fn gpu() -> Context {
    let validation = match std::env::var("TOPOCAST_VALIDATION").as_deref() {
        Ok("1") => Validation::IfAvailable,
        Ok("0") | Ok("off") => Validation::Off,
        _ => Validation::SyncIfAvailable,
    };
    let ctx = Context::with_options(ContextOptions {
        validation,
        adapter: None,
        presentation: false,
        nth: None,
    })
    .expect("a Vulkan device (lavapipe: apt-get install mesa-vulkan-drivers)");
    // The test command installs the layer; a run without it would hide errors.
    if validation != Validation::Off && std::env::var_os("TOPOCAST_ALLOW_NO_VALIDATION").is_none() {
        assert!(
            ctx.validation_enabled(),
            "VK_LAYER_KHRONOS_validation is not installed (apt-get install vulkan-validationlayers), \
             or set TOPOCAST_ALLOW_NO_VALIDATION=1 to run without it"
        );
    }
    ctx
}

/// Fails the test if the validation layer reported anything.
pub fn assert_validation_clean(ctx: &Context) {
    let messages = ctx.validation_messages();
    assert!(
        messages.is_empty(),
        "{} validation message(s):\n{}",
        messages.len(),
        messages.join("\n")
    );
}

/// Writes an image to target-independent `tests/failures/` for a person to inspect.
pub fn keep_image(name: &str, image: &Image) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/failures");
    let _ = std::fs::create_dir_all(&dir);
    let _ = image.save_png(&dir.join(format!("{name}.png")));
}

/// `n` random points inside the set's support bounds where the reference's
/// weight sum exceeds 1e-3 of one mean particle's peak weight, tried
/// `attempts` times. With `fill_near_particles` a sparse set is topped up
/// with points within half a support of a random particle; without it,
/// finding fewer than `n` fails the test.
pub fn covered_points(
    set: &topocast::ParticleSet,
    f: &topocast::render::reference::ReferenceField,
    n: usize,
    seed: u64,
    attempts: usize,
    fill_near_particles: bool,
) -> Vec<[f32; 3]> {
    use rand::{Rng, SeedableRng};
    let (lo, hi) = f.bounds.expect("a non-empty set");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let floor = 1e-3 * topocast::Kernel::WendlandC2.weight(0.0, set.mean_support());
    let mut points = Vec::new();
    for _ in 0..attempts {
        if points.len() == n {
            break;
        }
        let p = [0, 1, 2].map(|a| rng.gen_range(lo[a]..hi[a]) as f32);
        if f.sum(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .denominator
            > floor
        {
            points.push(p);
        }
    }
    if fill_near_particles {
        while points.len() < n {
            let i = rng.gen_range(0..set.len());
            let (p, h) = (set.positions[i], 0.5 * set.support[i]);
            points.push([0, 1, 2].map(|a| p[a] + rng.gen_range(-h..h) / 3f32.sqrt()));
        }
    }
    assert_eq!(points.len(), n, "could not find {n} covered points");
    points
}

/// The worst error of GPU (numerator, denominator) sums against the
/// reference, relative to the value with the field's range as the floor for
/// values near zero (Shepard interpolant).
pub fn worst_sample_error(
    f: &topocast::render::reference::ReferenceField,
    field: &[f32],
    points: &[[f32; 3]],
    sums: &[[f32; 2]],
) -> f64 {
    let range = topocast::ParticleSet::field_range(field);
    let scale = (range[1] - range[0]).abs() as f64;
    let mut worst = 0.0f64;
    for (p, s) in points.iter().zip(sums) {
        let expected = f
            .value(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .expect("a covered point");
        let got = topocast::data::field::FieldSum::from_gpu(*s)
            .value(topocast::Interpolant::Shepard)
            .expect("covered on the GPU too");
        worst = worst.max((got - expected).abs() / expected.abs().max(scale));
    }
    worst
}

/// Asserts that a GPU image or grid of values matches its f64 twin: NaN at
/// exactly the twin's NaN, elsewhere within 1e-5 of `scale`. Returns how
/// many of the twin's values are finite, and how many of those are non-zero.
pub fn agree_with_twin(name: &str, gpu: &[f32], cpu: &[f32], scale: f32) -> (usize, usize) {
    assert_eq!(gpu.len(), cpu.len(), "{name}: lengths");
    let (mut finite, mut nonzero) = (0, 0);
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        assert_eq!(
            g.is_nan(),
            c.is_nan(),
            "{name}: point {i}: {g} where the twin has {c}"
        );
        if !c.is_nan() {
            finite += 1;
            nonzero += (*c != 0.0) as usize;
            assert!(
                (g - c).abs() <= 1e-5 * scale,
                "{name}: point {i}: {g} against {c} (scale {scale})"
            );
        }
    }
    (finite, nonzero)
}
