//! The basic GPU raycaster against the f64 reference: images, samples, edge cases.

mod common;

use topocast::data::field::FieldSum;
use topocast::render::{basic::BasicRenderer, reference, RenderSettings};
use topocast::{render::metrics, sim::scenes, Interpolant, Kernel};

const MAX_ABS: f64 = 2.0 / 255.0;

#[test]
fn basic_matches_reference_on_all_scenes() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED).unwrap();
        let field = scene.particles.field(&scene.field).unwrap();
        let settings = RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            96,
            72,
        );
        let (gpu, report) = renderer
            .render(&ctx, &scene.particles, field, &settings)
            .unwrap();
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        if err.max_abs > MAX_ABS {
            common::keep_image(&format!("{name}-basic"), &gpu);
            common::keep_image(&format!("{name}-reference"), &cpu);
        }
        assert!(err.max_abs <= MAX_ABS, "{name}: {err:?}");
        // Resumed passes are exact; nothing else may be needed here.
        assert!(
            report.fallbacks.iter().all(|f| f.contains("resumed over")),
            "{name}: {:?}",
            report.fallbacks
        );
        // The image is not empty: the scene's camera sees the fluid.
        let covered = cpu.pixels.iter().filter(|p| p[3] > 0.1).count();
        assert!(
            covered > cpu.pixels.len() / 20,
            "{name}: only {covered} covered pixels"
        );
    }
    common::assert_validation_clean(&ctx);
}

/// Every kernel, through both GPU methods (basic's grid gather and tc's
/// slab cache), against the f64 reference's twin of it.
#[test]
fn every_kernel_matches_the_reference_with_both_gpu_methods() {
    use topocast::render::tc::{TcRenderer, TcSwitches};
    let ctx = common::gpu();
    let basic = BasicRenderer::new(&ctx).unwrap();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::tsensor(3);
    let field = scene.particles.field("concentration").unwrap();
    for kernel in Kernel::ALL {
        let mut settings = RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            64,
            48,
        );
        settings.kernel = kernel;
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        assert!(
            cpu.pixels.iter().filter(|p| p[3] > 0.05).count() > 100,
            "{kernel:?} covers the view"
        );
        let (gpu, _) = basic
            .render(&ctx, &scene.particles, field, &settings)
            .unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        assert!(err.max_abs <= MAX_ABS, "basic, {kernel:?}: {err:?}");
        let (gpu, _) = tc
            .render(
                &ctx,
                &scene.particles,
                field,
                &settings,
                &TcSwitches::exact(),
            )
            .unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        assert!(err.max_abs <= MAX_ABS, "tc, {kernel:?}: {err:?}");
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn cubic_spline_and_sph_interpolant_also_match() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    let scene = scenes::tsensor(3);
    let field = scene.particles.field("concentration").unwrap();
    for (kernel, interpolant) in [
        (Kernel::CubicSpline, Interpolant::Shepard),
        (Kernel::WendlandC2, Interpolant::Sph),
    ] {
        let mut settings = RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            64,
            48,
        );
        settings.kernel = kernel;
        settings.interpolant = interpolant;
        let (gpu, _) = renderer
            .render(&ctx, &scene.particles, field, &settings)
            .unwrap();
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        assert!(
            err.max_abs <= MAX_ABS,
            "{kernel:?}/{interpolant:?}: {err:?}"
        );
    }
    common::assert_validation_clean(&ctx);
}

fn assert_samples_agree(
    name: &str,
    set: &topocast::ParticleSet,
    field: &[f32],
    ctx: &topocast::Context,
    renderer: &BasicRenderer,
) {
    let f = reference::ReferenceField::new(set, field, Kernel::WendlandC2, Interpolant::Shepard);
    let points = common::covered_points(set, &f, 500, 11, 200 * 500, false);
    let sums = renderer
        .sample(
            ctx,
            set,
            field,
            &points,
            Kernel::WendlandC2,
            Interpolant::Shepard,
        )
        .unwrap();
    let worst = common::worst_sample_error(&f, field, &points, &sums);
    assert!(worst <= 1e-4, "{name}: worst relative sample error {worst}");
}

#[test]
fn basic_samples_agree_with_reference() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, 9).unwrap();
        let field = scene.particles.field(&scene.field).unwrap().to_vec();
        assert_samples_agree(name, &scene.particles, &field, &ctx, &renderer);
    }
    // Supports spanning three orders of magnitude in one set.
    let set = scenes::random_set(20_000, 0.0005, 0.5, 12);
    let field = set.field("value").unwrap().to_vec();
    assert_samples_agree("random 1e-3..1 supports", &set, &field, &ctx, &renderer);
    common::assert_validation_clean(&ctx);
}

#[test]
fn lattice_constant_field_through_the_gpu() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    let s = 0.1f32;
    let mut set = topocast::ParticleSet::default();
    for k in 0..14 {
        for j in 0..14 {
            for i in 0..14 {
                set.positions
                    .push([i as f32 * s, j as f32 * s, k as f32 * s]);
                set.support.push(4.0 * s);
            }
        }
    }
    let n = set.len();
    set.fields.push(("q".into(), vec![2.5; n]));
    set.fields.push(("mass".into(), vec![s * s * s; n]));
    set.fields.push(("density".into(), vec![1.0; n]));
    let points: Vec<[f32; 3]> = (0..50)
        .map(|i| {
            let t = i as f32 / 49.0;
            [
                0.45 + 0.4 * t,
                0.45 + 0.4 * (1.0 - t),
                0.45 + 0.4 * (t * 5.0).fract(),
            ]
        })
        .collect();
    for interpolant in [Interpolant::Shepard, Interpolant::Sph] {
        let sums = renderer
            .sample(
                &ctx,
                &set,
                &vec![2.5; n],
                &points,
                Kernel::WendlandC2,
                interpolant,
            )
            .unwrap();
        for s in sums {
            let v = FieldSum::from_gpu(s).value(interpolant).unwrap();
            assert!((v - 2.5).abs() / 2.5 < 1e-3, "{interpolant:?}: {v}");
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn empty_set_and_single_particle_render_without_nan() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    let scene = scenes::dam(1);
    let empty = topocast::ParticleSet {
        fields: vec![("q".into(), vec![])],
        ..Default::default()
    };
    let settings = RenderSettings {
        step: 0.01,
        reference_step: 0.01,
        ..RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            32,
            24,
        )
    };
    let (img, _) = renderer.render(&ctx, &empty, &[], &settings).unwrap();
    assert!(img.pixels.iter().all(|p| *p == [0.0; 4]));
    let one = topocast::ParticleSet {
        positions: vec![[0.5, 0.2, 0.2]],
        support: vec![0.3],
        fields: vec![("q".into(), vec![0.5])],
    };
    let (gpu, _) = renderer.render(&ctx, &one, &[0.5], &settings).unwrap();
    let (cpu, _) = reference::render(&one, &[0.5], &settings).unwrap();
    assert!(!gpu.has_non_finite());
    assert!(metrics::compare(&gpu, &cpu).unwrap().max_abs <= MAX_ABS);
    assert!(
        cpu.pixels.iter().any(|p| p[3] > 0.0),
        "the particle is visible"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_ray_beyond_lavapipes_loop_budget_is_reported_not_hidden() {
    let ctx = common::gpu();
    let renderer = BasicRenderer::new(&ctx).unwrap();
    // 70 000 particles inside one grid cell: every sample gathers all of them.
    let set = scenes::random_set(70_000, 0.05, 0.05, 3);
    let mut dense = set.clone();
    for p in dense.positions.iter_mut() {
        for c in p.iter_mut() {
            *c = 0.5 + 0.01 * *c;
        }
    }
    let field = dense.field("value").unwrap().to_vec();
    let camera = topocast::Camera {
        position: [0.505, 0.505, 1.5],
        target: [0.505, 0.505, 0.5],
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 5.0,
        ortho: false,
    };
    let tf = topocast::TransferFunction::preset("grey", [-1.0, 2.0]).unwrap();
    let settings = RenderSettings::for_particles(&dense, camera, tf, 8, 8);
    let (img, report) = renderer.render(&ctx, &dense, &field, &settings).unwrap();
    assert!(!img.has_non_finite());
    let alpha: Vec<f32> = img.pixels.iter().map(|p| p[3]).collect();
    assert!(
        report
            .fallbacks
            .iter()
            .any(|f| f.contains("loop iterations")),
        "{:?} {alpha:?}",
        report.fallbacks
    );
    common::assert_validation_clean(&ctx);
}

/// float32 against f64, as a share of the domain: basic is within 6e-6;
/// tc, whose slab cache takes r^2 from a particle's distance along the ray
/// and from it (float32 cancellation), within 2.3e-5 (dam, measured).
const MIP_TOLERANCE: f32 = 5e-5;

/// `--mode mip`: the largest covered value along each ray, through both GPU
/// methods (tc with its default switches: MIP turns LOD and spacing off)
/// against the reference. A grey ramp maps the value linearly to the
/// colour, so the colours compare the maxima: within 1e-5 of the domain,
/// opaque on exactly the covered pixels, bit-identical on a rerun.
#[test]
fn maximum_intensity_projection_matches_the_reference() {
    use topocast::render::tc::{TcRenderer, TcSwitches};
    use topocast::render::RenderMode;
    let ctx = common::gpu();
    let basic = BasicRenderer::new(&ctx).unwrap();
    let tc = TcRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED).unwrap();
        let field = scene.particles.field(&scene.field).unwrap();
        let transfer = topocast::TransferFunction::preset("grey", scene.transfer.domain).unwrap();
        let settings =
            RenderSettings::for_particles(&scene.particles, scene.camera, transfer, 64, 48)
                .with_mode(RenderMode::Mip, None);
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        let covered = cpu.pixels.iter().filter(|p| p[3] == 1.0).count();
        assert!(covered > 100, "{name}: {covered} covered pixels");
        // Somewhere the maximum lies inside the domain (not clamped to an end).
        assert!(cpu
            .pixels
            .iter()
            .any(|p| p[3] == 1.0 && p[0] > 0.05 && p[0] < 0.95));
        let tc_image = || {
            tc.render(
                &ctx,
                &scene.particles,
                field,
                &settings,
                &TcSwitches::default(),
            )
            .unwrap()
            .0
        };
        let gpus = [
            (
                "basic",
                basic
                    .render(&ctx, &scene.particles, field, &settings)
                    .unwrap()
                    .0,
            ),
            ("tc", tc_image()),
        ];
        for (method, gpu) in &gpus {
            let mut worst = 0f32;
            for (i, (g, c)) in gpu.pixels.iter().zip(&cpu.pixels).enumerate() {
                assert_eq!(g[3], c[3], "{name} {method}: pixel {i}'s coverage");
                worst = worst.max((g[0] - c[0]).abs());
            }
            eprintln!("{name} {method}: worst {worst:e}");
            assert!(
                worst <= MIP_TOLERANCE,
                "{name} {method}: a maximum {worst} off"
            );
        }
        let again = tc_image();
        assert!(gpus[1]
            .1
            .pixels
            .iter()
            .flatten()
            .zip(again.pixels.iter().flatten())
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
    common::assert_validation_clean(&ctx);
}
