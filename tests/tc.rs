//! The topology-cached raycaster against the f64 reference, and each switch.

mod common;

use topocast::render::tc::{packet_stride, TcRenderer, TcSwitches};
use topocast::render::{reference, RenderMode, RenderSettings};
use topocast::{render::metrics, sim::scenes};

const MAX_ABS: f64 = 2.0 / 255.0;

fn no_lod() -> TcSwitches {
    TcSwitches {
        lod: false,
        ..Default::default()
    }
}

/// The exact variants: without LOD, and without LOD with each other switch off.
fn exact_switch_sets() -> [TcSwitches; 4] {
    [
        no_lod(),
        TcSwitches {
            node_cache: false,
            ..no_lod()
        },
        TcSwitches {
            influence_cache: false,
            ..no_lod()
        },
        TcSwitches {
            slab_cache: false,
            ..no_lod()
        },
    ]
}

/// The same view rendered by tc with LOD (the default switches) and without it.
fn with_and_without_lod(
    ctx: &topocast::Context,
    tc: &TcRenderer,
    set: &topocast::ParticleSet,
    field: &[f32],
    settings: &RenderSettings,
) -> (Rendered, Rendered) {
    let with_lod = tc
        .render(ctx, set, field, settings, &TcSwitches::default())
        .unwrap();
    let exact = tc.render(ctx, set, field, settings, &no_lod()).unwrap();
    (with_lod, exact)
}

/// An image and the report of the render that made it.
type Rendered = (topocast::Image, topocast::render::RenderReport);

/// A scene seen from `factor` times its camera's distance at 800x600, and
/// its f64 reference image.
fn far_view(scene: scenes::Scene, factor: f64) -> (scenes::Scene, RenderSettings, topocast::Image) {
    let camera = scene.camera.moved_away(factor).unwrap();
    let settings =
        RenderSettings::for_particles(&scene.particles, camera, scene.transfer.clone(), 800, 600);
    let field = scene.particles.field(&scene.field).unwrap();
    let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
    (scene, settings, cpu)
}

/// The fountain seen from 4x its camera's distance, where slabs outgrow the
/// leaves.
fn far_fountain() -> (scenes::Scene, RenderSettings, topocast::Image) {
    far_view(scenes::fountain(scenes::DEFAULT_SEED), 4.0)
}

#[test]
fn tc_without_lod_matches_reference_on_all_scenes() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED).unwrap();
        let field = scene.particles.field(&scene.field).unwrap();
        // At this size slabs both smaller and larger than a leaf occur (node cache and per-ray paths).
        let settings = RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            120,
            90,
        );
        let (gpu, report) = tc
            .render(&ctx, &scene.particles, field, &settings, &no_lod())
            .unwrap();
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        if err.max_abs > MAX_ABS {
            common::keep_image(&format!("{name}-tc"), &gpu);
            common::keep_image(&format!("{name}-tc-reference"), &cpu);
        }
        assert!(
            err.max_abs <= MAX_ABS && err.psnr_db >= 45.0,
            "{name}: {err:?}"
        );
        assert!(
            report.fallbacks.iter().all(|f| !f.contains("cut")),
            "{name}: {:?}",
            report.fallbacks
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn every_switch_removes_a_mechanism_but_not_accuracy() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::fountain(4);
    let field = scene.particles.field("concentration").unwrap();
    // A close view, so that slabs stay smaller than a leaf (the node-cache path).
    let mut camera = scene.camera;
    for a in 0..3 {
        camera.position[a] = camera.target[a] + 0.35 * (camera.position[a] - camera.target[a]);
    }
    let settings =
        RenderSettings::for_particles(&scene.particles, camera, scene.transfer.clone(), 96, 72);
    let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
    for switches in exact_switch_sets() {
        let (gpu, report) = tc
            .render(&ctx, &scene.particles, field, &settings, &switches)
            .unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        assert!(
            err.max_abs <= MAX_ABS,
            "{}: {err:?} {:?}",
            switches.label(),
            report.fallbacks
        );
    }
    common::assert_validation_clean(&ctx);
}

/// Supports half the cube wide: every list holds nearly every particle, so a
/// slab needs more loop iterations than one pass may spend. Its subgroup
/// pauses between two rounds of references and the next pass goes on from
/// its partial sums: exact, and no batch is cut, with every switch (LOD off).
#[test]
fn a_slab_too_large_for_one_pass_pauses_and_stays_exact() {
    let ctx = common::gpu();
    let mut tc = TcRenderer::new(&ctx).unwrap();
    let set = scenes::random_set(20_000, 0.5, 0.5, 81);
    let field = set.field("value").unwrap();
    let camera = set.three_quarter_view();
    let domain = topocast::ParticleSet::field_range(field);
    let tf = topocast::TransferFunction::preset("coolwarm", domain).unwrap();
    let settings = RenderSettings::for_particles(&set, camera, tf, 64, 48);
    let (cpu, _) = reference::render(&set, field, &settings).unwrap();
    // One ray per invocation (what a frame this small and a GPU cast) and,
    // where the subgroups allow, the count of a large frame on lavapipe (2)
    // and a wider one (4).
    let mut counts = vec![1];
    if ctx.info().subgroup_size == 8 {
        counts.push(tc.rays_per_invocation(&ctx, 800 * 600));
        counts.push(4);
    }
    for (rays, switches) in counts
        .iter()
        .flat_map(|&r| exact_switch_sets().map(|s| (r, s)))
    {
        tc.set_rays_per_invocation(&ctx, Some(rays)).unwrap();
        let (gpu, report) = tc.render(&ctx, &set, field, &settings, &switches).unwrap();
        let err = metrics::compare(&gpu, &cpu).unwrap();
        let label = format!("{} at {rays} rays per invocation", switches.label());
        assert!(err.rmse <= 1e-6, "{label}: {err:?} {:?}", report.fallbacks);
        assert!(
            report
                .fallbacks
                .iter()
                .any(|f| f.contains("paused inside a slab")),
            "{label}: no slab paused {:?}",
            report.fallbacks
        );
        // (A paused slab goes on in the next pass, and the report counts it.)
        assert!(
            report.passes.is_some_and(|p| p >= 2),
            "{label}: {:?} passes",
            report.passes
        );
        assert!(
            report.fallbacks.iter().all(|f| !f.contains("may be wrong")),
            "{label}: {:?}",
            report.fallbacks
        );
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn tc_renders_are_deterministic_and_finite() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::tsensor(6);
    let field = scene.particles.field("concentration").unwrap();
    let settings = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        64,
        48,
    );
    let (a, _) = tc
        .render(
            &ctx,
            &scene.particles,
            field,
            &settings,
            &TcSwitches::default(),
        )
        .unwrap();
    let (b, _) = tc
        .render(
            &ctx,
            &scene.particles,
            field,
            &settings,
            &TcSwitches::default(),
        )
        .unwrap();
    assert!(!a.has_non_finite());
    assert_eq!(a.pixels, b.pixels, "two renders of the same input differ");
    // An empty set renders empty.
    let empty = topocast::ParticleSet {
        fields: vec![("q".into(), vec![])],
        ..Default::default()
    };
    let (e, _) = tc
        .render(&ctx, &empty, &[], &settings, &TcSwitches::default())
        .unwrap();
    assert!(e.pixels.iter().all(|p| *p == [0.0; 4]));
    common::assert_validation_clean(&ctx);
}

/// A 20^3 lattice of spacing 0.05 (supports 2.5 spacings) carrying the field
/// `f` of each position, and a camera looking at its centre.
fn lattice(f: impl Fn([f32; 3]) -> f32) -> (topocast::ParticleSet, Vec<f32>, topocast::Camera) {
    let s = 0.05f32;
    let mut set = topocast::ParticleSet::default();
    let mut q = Vec::new();
    for k in 0..20 {
        for j in 0..20 {
            for i in 0..20 {
                let p = [i as f32 * s, j as f32 * s, k as f32 * s];
                set.positions.push(p);
                set.support.push(2.5 * s);
                q.push(f(p));
            }
        }
    }
    set.fields.push(("f".into(), q.clone()));
    let camera = topocast::Camera {
        position: [1.9, 1.4, 2.2],
        target: [0.475, 0.475, 0.475],
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 30.0,
        ortho: false,
    };
    (set, q, camera)
}

/// The largest colour jump between neighbouring pixels across packet borders
/// (every `stride` pixels) and inside packets, over the pixel pairs `counts`
/// accepts; and how many pairs it accepted.
fn seam_jumps(
    img: &topocast::render::Image,
    stride: usize,
    counts: impl Fn([f32; 4], [f32; 4]) -> bool,
) -> (f32, f32, usize) {
    let (w, h) = (img.width as usize, img.height as usize);
    let px = |x: usize, y: usize| img.pixels[y * w + x];
    let (mut across, mut inside, mut pairs) = (0.0f32, 0.0f32, 0usize);
    for y in 0..h {
        for x in 0..w {
            for (nx, ny, border) in [
                (x + 1, y, (x + 1) % stride == 0),
                (x, y + 1, (y + 1) % stride == 0),
            ] {
                if nx >= w || ny >= h || !counts(px(x, y), px(nx, ny)) {
                    continue;
                }
                pairs += 1;
                let (a, b) = (px(x, y), px(nx, ny));
                let j = (0..4).map(|c| (a[c] - b[c]).abs()).fold(0.0f32, f32::max);
                if border {
                    across = across.max(j)
                } else {
                    inside = inside.max(j)
                }
            }
        }
    }
    (across, inside, pairs)
}

#[test]
fn no_seam_between_packets() {
    // A smooth field (a lattice with a linear ramp): the largest jump between
    // neighbouring pixels across a packet (slab) border must be no larger
    // than the largest jump inside packets.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (set, q, camera) = lattice(|p| p[0] / 0.95);
    let tf = topocast::TransferFunction::preset("viridis", [0.0, 1.0]).unwrap();
    let settings = RenderSettings::for_particles(&set, camera, tf, 96, 96);
    let (img, _) = tc
        .render(&ctx, &set, &q, &settings, &TcSwitches::default())
        .unwrap();
    let (across, inside, _) = seam_jumps(&img, tc.shape.edge as usize, |_, _| true);
    assert!(inside > 0.0, "the ramp is visible");
    assert!(
        across <= inside,
        "seam: {across} across packet borders, {inside} inside"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn no_seam_in_isosurface_shading() {
    // A sphere as the isosurface of a radial field: its shading varies smoothly,
    // and the gradients at packet borders come from the border rays that the
    // packets share. Among pixels the opaque surface covers, the largest
    // shading jump across a packet border must be no larger than inside packets.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (set, q, camera) = lattice(|p| {
        let c = 0.475f32;
        ((p[0] - c).powi(2) + (p[1] - c).powi(2) + (p[2] - c).powi(2)).sqrt() / 0.5
    });
    let tf = topocast::TransferFunction::preset("viridis", [0.0, 1.0]).unwrap();
    let settings = RenderSettings::for_particles(&set, camera, tf, 96, 96)
        .with_mode(RenderMode::Iso, Some(0.6));
    let (img, _) = tc
        .render(&ctx, &set, &q, &settings, &TcSwitches::default())
        .unwrap();
    let (cpu, _) = reference::render(&set, &q, &settings).unwrap();
    let err = metrics::compare(&img, &cpu).unwrap();
    assert!(err.max_abs <= MAX_ABS, "{err:?}");
    let stride = packet_stride(tc.shape.edge, RenderMode::Iso) as usize;
    let (across, inside, pairs) = seam_jumps(&img, stride, |a, b| a[3] >= 0.999 && b[3] >= 0.999);
    assert!(
        pairs > 1000,
        "the sphere covers the view: {pairs} pixel pairs"
    );
    assert!(inside > 0.0, "the shading varies");
    assert!(
        across <= inside,
        "seam: {across} across packet borders, {inside} inside"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn iso_and_mixed_match_the_reference_on_all_scenes() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED).unwrap();
        let field = scene.particles.field(&scene.field).unwrap();
        for mode in [RenderMode::Iso, RenderMode::Mixed] {
            let settings = RenderSettings::for_particles(
                &scene.particles,
                scene.camera,
                scene.transfer.clone(),
                120,
                90,
            )
            .with_mode(mode, None);
            let (gpu, _) = tc
                .render(&ctx, &scene.particles, field, &settings, &no_lod())
                .unwrap();
            let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
            let err = metrics::compare(&gpu, &cpu).unwrap();
            if err.max_abs > MAX_ABS {
                common::keep_image(&format!("{name}-{mode:?}-tc"), &gpu);
                common::keep_image(&format!("{name}-{mode:?}-tc-reference"), &cpu);
            }
            assert!(
                err.max_abs <= MAX_ABS && err.psnr_db >= 45.0,
                "{name} {mode:?}: {err:?}"
            );
            // The surface is there: some pixels differ from the volume rendering.
            let dvr = RenderSettings {
                mode: RenderMode::Dvr,
                ..settings.clone()
            };
            let (volume, _) = tc
                .render(&ctx, &scene.particles, field, &dvr, &no_lod())
                .unwrap();
            let differ = gpu
                .pixels
                .iter()
                .zip(&volume.pixels)
                .filter(|(a, b)| (0..4).any(|c| (a[c] - b[c]).abs() > 0.05))
                .count();
            assert!(
                differ > 50,
                "{name} {mode:?}: only {differ} pixels show a surface"
            );
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn lod_is_skipped_only_where_it_cannot_engage() {
    // Where `lod_cannot_engage` says so, the LOD variant renders exactly what
    // the variant without LOD renders (so tc may use the cheaper one); where
    // slabs grow beyond a leaf (a small image), it says no.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::fountain(3);
    let field = scene.particles.field(&scene.field).unwrap();
    let built = topocast::octree::build_for(
        &ctx,
        &tc.octree,
        &scene.particles,
        field,
        topocast::octree::DEFAULT_MAX_DEPTH,
    )
    .unwrap();
    let leaf = built.stats.root_edge / (1u32 << built.stats.depth) as f32;
    // (The footprint rule alone: a finite tolerance also spaces samples.)
    let lod = TcSwitches {
        tolerance: f32::INFINITY,
        ..TcSwitches::default()
    };
    let small = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        40,
        30,
    );
    assert!(!topocast::render::tc::lod_cannot_engage(
        &scene.particles,
        &small,
        &lod,
        tc.shape,
        leaf
    ));
    let settings = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        800,
        600,
    );
    assert!(topocast::render::tc::lod_cannot_engage(
        &scene.particles,
        &settings,
        &lod,
        tc.shape,
        leaf
    ));
    let target =
        topocast::render::tc::TcTarget::new(&ctx, 800, 600, tc.shape.edge, RenderMode::Dvr)
            .unwrap();
    let mut timer = topocast::gpu::GpuTimer::new(&ctx, 8).unwrap();
    let with_lod = cast_image(
        &ctx, &tc, &built, &target, &settings, &lod, false, &mut timer,
    );
    let without = cast_image(
        &ctx,
        &tc,
        &built,
        &target,
        &settings,
        &no_lod(),
        false,
        &mut timer,
    );
    assert_eq!(
        with_lod.pixels, without.pixels,
        "LOD engaged where it was said not to"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn lod_levels_agree_across_packets() {
    // The LOD level follows the slab's distance only, so at one sample index
    // every packet reads the same level and LOD leaves no packet-sized
    // patchwork (as it did when each packet chose its level from the box of
    // its live samples): where LOD engages, neighbouring pixels across packet
    // borders differ on average no more than neighbours inside packets.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::fountain(scenes::DEFAULT_SEED);
    let field = scene.particles.field(&scene.field).unwrap();
    let settings = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        200,
        150,
    );
    let ((with_lod, _), (exact, _)) =
        with_and_without_lod(&ctx, &tc, &scene.particles, field, &settings);
    assert!(
        metrics::compare(&with_lod, &exact).unwrap().max_abs > 1e-2,
        "LOD engages at this size"
    );
    let edge = tc.shape.edge as usize;
    let (w, h) = (200usize, 150usize);
    let px = |x: usize, y: usize| with_lod.pixels[y * w + x];
    let jump = |a: [f32; 4], b: [f32; 4]| {
        (0..4).map(|c| (a[c] - b[c]).abs()).fold(0.0f32, f32::max) as f64
    };
    let (mut across, mut n_across, mut inside, mut n_inside) = (0.0f64, 0usize, 0.0f64, 0usize);
    for y in 0..h - 1 {
        for x in 0..w - 1 {
            for (nx, ny, border) in [
                (x + 1, y, (x + 1) % edge == 0),
                (x, y + 1, (y + 1) % edge == 0),
            ] {
                let j = jump(px(x, y), px(nx, ny));
                if border {
                    across += j;
                    n_across += 1;
                } else {
                    inside += j;
                    n_inside += 1;
                }
            }
        }
    }
    let (across, inside) = (across / n_across as f64, inside / n_inside as f64);
    eprintln!("mean jump across packet borders {across}, inside {inside}");
    assert!(
        across <= 1.25 * inside,
        "LOD patchwork: mean jump {across} across packet borders, {inside} inside"
    );
    common::assert_validation_clean(&ctx);
}

#[test]
fn far_camera_engages_lod_at_full_size() {
    // Table 1's LOD column is measured from a camera 4x the scene's distance
    // (BENCHMARKS.md): there slabs outgrow the leaves even at 800x600, so LOD
    // must engage (the image differs from the full-detail one), while the
    // full-detail variant still matches the reference.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (scene, settings, cpu) = far_fountain();
    let field = scene.particles.field(&scene.field).unwrap();
    let ((with_lod, lod_report), (exact, exact_report)) =
        with_and_without_lod(&ctx, &tc, &scene.particles, field, &settings);
    assert!(metrics::compare(&exact, &cpu).unwrap().max_abs <= MAX_ABS);
    let lod_error = metrics::compare(&with_lod, &cpu).unwrap();
    // Far beyond float32 rounding, where exact tc and the reference differ.
    let lod_change = metrics::compare(&with_lod, &exact).unwrap();
    assert!(
        lod_change.max_abs > 1e-3,
        "LOD engages from afar: {lod_change:?}"
    );
    // The counters say how much of the frame LOD reconstructed, and none without it.
    let (lod_work, exact_work) = (lod_report.work.unwrap(), exact_report.work.unwrap());
    assert!(
        lod_work.coarse_samples > 0 && lod_work.coarse_samples <= lod_work.samples,
        "{lod_work:?}"
    );
    assert_eq!(exact_work.coarse_samples, 0, "{exact_work:?}");
    assert_eq!(exact_work.coarse_sample_share(), Some(0.0));
    assert!(lod_error.covered_pixels > 0);
    assert!(scene.camera.moved_away(0.0).is_err());
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_slab_that_outgrows_the_node_cache_goes_ray_by_ray() {
    // From 16x the dam's distance a subgroup's rays lie more than a leaf
    // apart, so its slab's box spans more than 2 leaves per axis. Each ray
    // then gathers its own samples together (one node-cache fill per ray and
    // slab, fewer fills than samples), sample by sample only where even its
    // box does not fit, and stays exact.
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (scene, settings, cpu) = far_view(scenes::dam(scenes::DEFAULT_SEED), 16.0);
    let field = scene.particles.field(&scene.field).unwrap();
    let (image, report) = tc
        .render(&ctx, &scene.particles, field, &settings, &no_lod())
        .unwrap();
    let error = metrics::compare(&image, &cpu).unwrap();
    assert!(error.covered_pixels > 100, "{error:?}");
    assert!(error.max_abs <= MAX_ABS, "{error:?}");
    let work = report.work.unwrap();
    assert!(
        work.node_cache_fills > 0 && work.node_cache_fills < work.samples,
        "one fill per ray's slab, not per sample: {work:?}"
    );
    common::assert_validation_clean(&ctx);
}

/// The error tolerance (`TcSwitches::tolerance`): 0 renders the image
/// without LOD; a small one keeps the far camera's error within 1 % of the
/// covered pixels where the paper's footprint rule alone (infinity, the
/// default) leaves most of them off; a loose one lets LOD engage in part,
/// with less error than the footprint rule.
#[test]
fn the_error_tolerance_bounds_what_lod_costs() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (scene, settings, cpu) = far_fountain();
    let field = scene.particles.field(&scene.field).unwrap();
    let render = |tolerance: f32| {
        let switches = TcSwitches {
            tolerance,
            ..TcSwitches::default()
        };
        let (image, report) = tc
            .render(&ctx, &scene.particles, field, &settings, &switches)
            .unwrap();
        let error = metrics::compare(&image, &cpu).unwrap();
        (image, error, report.work.unwrap())
    };
    let (exact, _) = tc
        .render(&ctx, &scene.particles, field, &settings, &no_lod())
        .unwrap();
    let (zero, _, zero_work) = render(0.0);
    assert!(zero.pixels == exact.pixels, "tolerance 0 is --no-lod");
    assert_eq!(zero_work.coarse_samples, 0);
    let (_, rule, rule_work) = render(f32::INFINITY);
    let (_, tight, _) = render(0.03);
    let (_, loose, loose_work) = render(0.5);
    assert!(
        rule.frac_covered_pixels_over_3pct > 0.5 && rule_work.coarse_samples > 0,
        "the footprint rule alone: {rule:?}"
    );
    assert!(
        tight.frac_covered_pixels_over_3pct <= 0.01 && tight.psnr_db >= 45.0,
        "tolerance 0.03: {tight:?}"
    );
    assert!(
        loose_work.coarse_samples > 0
            && loose.frac_covered_pixels_over_3pct < rule.frac_covered_pixels_over_3pct,
        "tolerance 0.5: {loose:?} ({loose_work:?}) against {rule:?}"
    );
    common::assert_validation_clean(&ctx);
}

/// Adaptive sample spacing under the default tolerance: at the fountain's
/// own camera (where LOD cannot engage) part of every ray is sampled 2 steps
/// apart, the report says so, and the image stays within the bound
/// (at most 1 % of covered pixels off by more than 3 %, PSNR 45 dB); a
/// tighter tolerance spaces fewer samples, and 0 samples every step.
#[test]
fn adaptive_spacing_stays_within_its_tolerance() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::fountain(scenes::DEFAULT_SEED);
    let field = scene.particles.field(&scene.field).unwrap();
    let settings = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        200,
        150,
    );
    let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
    let render = |tolerance: f32| {
        let switches = TcSwitches {
            tolerance,
            ..TcSwitches::default()
        };
        tc.render(&ctx, &scene.particles, field, &settings, &switches)
            .unwrap()
    };
    let (default, report) = render(topocast::render::tc::DEFAULT_TOLERANCE);
    let error = metrics::compare(&default, &cpu).unwrap();
    let share = report.work.unwrap().coarse_sample_share().unwrap();
    assert!(
        error.frac_covered_pixels_over_3pct <= 0.01 && error.psnr_db >= 45.0,
        "default tolerance: {error:?}"
    );
    assert!(share > 0.05, "coarse share {share}");
    assert!(
        report.fallbacks.iter().any(|f| f.contains("steps apart")),
        "{:?}",
        report.fallbacks
    );
    let (_, tight) = render(0.001);
    let tight_share = tight.work.unwrap().coarse_sample_share().unwrap();
    assert!(tight_share < share, "{tight_share} against {share}");
    // A loose tolerance spaces 4 steps apart and from a ray's first slab:
    // fewer samples, and no pixel off by much more than it allows (the
    // estimate is a prediction, not a bound: ARCHITECTURE.md).
    let default_samples = report.work.unwrap().samples;
    for loose in [0.05f32, 0.1, 0.2, 1.0] {
        let (image, loose_report) = render(loose);
        let samples = loose_report.work.unwrap().samples;
        assert!(
            samples * 10 < default_samples * 8,
            "E = {loose}: {samples} samples against {default_samples}"
        );
        let error = metrics::compare(&image, &cpu).unwrap();
        assert!(
            error.max_abs <= 1.25 * loose as f64,
            "E = {loose}: {error:?}"
        );
    }
    let (zero, zero_report) = render(0.0);
    let (exact, _) = tc
        .render(&ctx, &scene.particles, field, &settings, &no_lod())
        .unwrap();
    assert!(
        zero.pixels == exact.pixels,
        "tolerance 0 samples every step"
    );
    assert_eq!(zero_report.work.unwrap().coarse_samples, 0);
    let exact_error = metrics::compare(&zero, &cpu).unwrap();
    assert!(exact_error.max_abs <= MAX_ABS, "{exact_error:?}");
    common::assert_validation_clean(&ctx);
}

/// Pass 0 launches only the packets whose rays may meet the particles: the
/// GPU's rectangle is its CPU twin's, shrinks as the camera backs away, is
/// every packet with the eye inside the box, and drops no covered pixel (the
/// exact variant still matches the reference from 16x the distance).
#[test]
fn pass_zero_runs_only_the_packets_that_see_the_particles() {
    use topocast::render::tc::{packet_rect, TcTarget, PACKET_RECT_ENTRY};
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let scene = scenes::fountain(scenes::DEFAULT_SEED);
    let field = scene.particles.field(&scene.field).unwrap();
    let built = topocast::octree::build_for(
        &ctx,
        &tc.octree,
        &scene.particles,
        field,
        topocast::octree::DEFAULT_MAX_DEPTH,
    )
    .unwrap();
    let bounds: topocast::gpu::types::Bounds = ctx.read_pod(&built.tree.bounds, 1).unwrap()[0];
    let (lo, hi) = (
        [bounds.lo[0], bounds.lo[1], bounds.lo[2]],
        [bounds.hi[0], bounds.hi[1], bounds.hi[2]],
    );
    let (w, h) = (200, 150);
    let target = TcTarget::new(&ctx, w, h, tc.shape.edge, RenderMode::Dvr).unwrap();
    let mut timer = topocast::gpu::GpuTimer::new(&ctx, 8).unwrap();
    let mut counts = Vec::new();
    // The eye inside the particles' box: every packet.
    let inside = topocast::Camera {
        position: std::array::from_fn(|a| (lo[a] + 0.25 * (hi[a] - lo[a])) as f64),
        ..scene.camera
    };
    for (distance, camera) in [1.0, 4.0, 16.0]
        .into_iter()
        .map(|d| (d, scene.camera.moved_away(d).unwrap()))
        .chain(std::iter::once((0.0, inside)))
    {
        let settings =
            RenderSettings::for_particles(&scene.particles, camera, scene.transfer.clone(), w, h);
        let image = cast_image(
            &ctx,
            &tc,
            &built,
            &target,
            &settings,
            &no_lod(),
            true,
            &mut timer,
        );
        let entries: Vec<[u32; 4]> = ctx
            .read_pod(&target.unfinished, PACKET_RECT_ENTRY as usize + 1)
            .unwrap();
        let gpu = entries[PACKET_RECT_ENTRY as usize];
        let cpu = packet_rect(lo, hi, &settings, target.packets, target.stride).unwrap();
        assert_eq!(
            [gpu[3] & 0xFFFF, gpu[3] >> 16, gpu[0], gpu[1]],
            [cpu[0], cpu[1], cpu[2], cpu[3]],
            "distance {distance}: GPU {gpu:?}, CPU twin {cpu:?}"
        );
        if distance == 0.0 {
            assert_eq!([cpu[2], cpu[3]], target.packets, "eye inside: every packet");
        } else {
            counts.push(cpu[2] * cpu[3]);
        }
        if distance == 16.0 {
            let (truth, _) = reference::render(&scene.particles, field, &settings).unwrap();
            let error = metrics::compare(&image, &truth).unwrap();
            assert!(error.max_abs <= MAX_ABS, "16x: {error:?}");
            assert!(error.covered_pixels > 0);
        }
    }
    assert!(
        counts[0] > counts[1] && counts[1] > counts[2] && counts[2] >= 1,
        "{counts:?}"
    );
    common::assert_validation_clean(&ctx);
}

/// Frames on one reused target (as simulate, view and embedding render) are
/// each the same image: a packet resumed in a later pass must never read
/// pixels of an earlier frame. It did without the influence cache on the
/// 131k-particle dam simulated to t = 0.27 s (320x240, the scene's camera:
/// exact, then RMSE 2.9e-3, 5.0e-3 over three frames); producing that set
/// takes minutes, so this test guards the property on a quick set that does
/// not hit that case (it passes with and without the fix).
#[test]
fn frames_on_a_reused_target_do_not_see_earlier_frames() {
    use topocast::render::tc::{lod_cannot_engage, SlabShape};
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    // Large supports: heavy gathers, so packets pause and resume across passes.
    let (set, settings, built, target, mut timer) = random_frame(&ctx, &tc, 0.12, 0.12, 17);
    let leaf = built.stats.root_edge / (1u32 << built.stats.depth) as f32;
    for switches in TcSwitches::table1() {
        let idle = lod_cannot_engage(&set, &settings, &switches, SlabShape::default(), leaf);
        let mut first = None;
        for frame in 0..3 {
            let image = cast_image(
                &ctx, &tc, &built, &target, &settings, &switches, idle, &mut timer,
            );
            match &first {
                None => first = Some(image),
                Some(f) => assert!(
                    f.pixels == image.pixels,
                    "{}: frame {frame} differs from frame 0",
                    switches.label()
                ),
            }
        }
    }
    common::assert_validation_clean(&ctx);
}

/// An invocation may carry several rays (2 on lavapipe, 1 on GPUs with
/// subgroups of 16 or more): every count renders the image of one ray per invocation,
/// the layout a GPU runs, in each mode and without each cache.
#[test]
fn every_count_of_rays_per_invocation_renders_the_same_image() {
    let ctx = common::gpu();
    let mut tc = TcRenderer::new(&ctx).unwrap();
    let auto = tc.rays_per_invocation(&ctx, 800 * 600);
    if ctx.info().subgroup_size == 8 {
        assert_eq!(auto, 2, "subgroups of 8 carry a 4x4 block of 16 rays");
    }
    assert_eq!(
        tc.rays_per_invocation(&ctx, 64 * 48),
        1,
        "a small frame casts the leaner variant"
    );
    let scene = scenes::by_name("dam", scenes::DEFAULT_SEED).unwrap();
    let field = scene.particles.field(&scene.field).unwrap();
    for mode in [RenderMode::Dvr, RenderMode::Iso, RenderMode::Mixed] {
        let settings = RenderSettings::for_particles(
            &scene.particles,
            scene.camera,
            scene.transfer.clone(),
            72,
            56,
        )
        .with_mode(mode, None);
        let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
        let switch_sets: &[TcSwitches] = if mode == RenderMode::Dvr {
            &exact_switch_sets()
        } else {
            &exact_switch_sets()[..1]
        };
        for switches in switch_sets {
            let mut images = Vec::new();
            // (Every count on the plainest variant; the GPU's and lavapipe's on the others.)
            let counts: &[u32] = if switches.label() == no_lod().label() && mode == RenderMode::Dvr
            {
                &[1, 2, 4, 8]
            } else {
                &[1, 4]
            };
            for &rays in counts {
                tc.set_rays_per_invocation(&ctx, Some(rays)).unwrap();
                let (image, _) = tc
                    .render(&ctx, &scene.particles, field, &settings, switches)
                    .unwrap();
                let err = metrics::compare(&image, &cpu).unwrap();
                assert!(
                    err.max_abs <= MAX_ABS,
                    "{mode:?} {} at {rays} rays per invocation: {err:?}",
                    switches.label()
                );
                images.push((rays, image));
            }
            assert!(
                images[0].1.pixels.iter().any(|p| p[3] > 0.1),
                "something is drawn"
            );
            for (rays, image) in &images[1..] {
                let err = metrics::compare(image, &images[0].1).unwrap();
                assert!(
                    err.max_abs <= 1e-5,
                    "{mode:?} {}: {rays} rays per invocation against 1: {err:?}",
                    switches.label()
                );
            }
        }
    }
    assert!(tc.set_rays_per_invocation(&ctx, Some(3)).is_err());
    assert!(tc.set_rays_per_invocation(&ctx, Some(16)).is_err());
    tc.set_rays_per_invocation(&ctx, None).unwrap();
    assert_eq!(tc.rays_per_invocation(&ctx, 800 * 600), auto);
    common::assert_validation_clean(&ctx);
}

/// Where the tree has no room for its entries' copies of their particles, the
/// cast reads each particle through its index: the same particles in the same
/// order, so the same image to the bit.
#[test]
fn a_tree_without_entry_copies_renders_the_same_image() {
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (_, settings, mut built, target, mut timer) = random_frame(&ctx, &tc, 0.05, 0.08, 23);
    assert!(
        built.tree.entry_copies,
        "a small set's tree has room for the copies"
    );
    for switches in TcSwitches::table1() {
        let mut images = Vec::new();
        for copies in [true, false] {
            built.tree.entry_copies = copies;
            images.push(cast_image(
                &ctx, &tc, &built, &target, &settings, &switches, false, &mut timer,
            ));
        }
        assert!(
            images[0].pixels.iter().any(|p| p[3] > 0.0),
            "{}: something is drawn",
            switches.label()
        );
        assert!(
            images[0].pixels == images[1].pixels,
            "{}: the image depends on the entries' copies",
            switches.label()
        );
    }
    common::assert_validation_clean(&ctx);
}

/// One tc frame on a built tree and target, and the image it leaves there.
#[allow(clippy::too_many_arguments)]
fn cast_image(
    ctx: &topocast::gpu::Context,
    tc: &TcRenderer,
    built: &topocast::octree::BuiltOctree,
    target: &topocast::render::tc::TcTarget,
    settings: &RenderSettings,
    switches: &TcSwitches,
    lod_idle: bool,
    timer: &mut topocast::gpu::GpuTimer,
) -> topocast::Image {
    tc.render_frame(
        ctx,
        &built.particles,
        &built.tree,
        target,
        settings,
        switches,
        lod_idle,
        timer,
    )
    .unwrap();
    target.frame.read_image(ctx).unwrap()
}

/// 6,000 random particles with supports in [h_min, h_max], the three-quarter
/// view at 64x48, the tree built, a DVR target and a timer.
fn random_frame(
    ctx: &topocast::gpu::Context,
    tc: &TcRenderer,
    h_min: f32,
    h_max: f32,
    seed: u64,
) -> (
    topocast::ParticleSet,
    RenderSettings,
    topocast::octree::BuiltOctree,
    topocast::render::tc::TcTarget,
    topocast::gpu::GpuTimer,
) {
    use topocast::render::tc::{SlabShape, TcTarget};
    let set = scenes::random_set(6000, h_min, h_max, seed);
    let field = set.field("value").unwrap().to_vec();
    let camera = set.three_quarter_view();
    let transfer =
        topocast::TransferFunction::preset("coolwarm", topocast::ParticleSet::field_range(&field))
            .unwrap();
    let settings = RenderSettings::for_particles(&set, camera, transfer, 64, 48);
    let built = topocast::octree::build_for(ctx, &tc.octree, &set, &field, 8).unwrap();
    let target = TcTarget::new(ctx, 64, 48, SlabShape::default().edge, RenderMode::Dvr).unwrap();
    let timer = topocast::gpu::GpuTimer::new(ctx, 8).unwrap();
    (set, settings, built, target, timer)
}

/// `--ortho`: parallel rays from their own origins. tc (exact, each
/// mechanism off in turn, and at the default tolerance), basic and the
/// packets pass 0 runs agree with the f64 reference and the CPU twin on
/// every scene, near and far; the image is not the perspective one.
#[test]
fn orthographic_views_match_the_reference() {
    use topocast::render::basic::BasicRenderer;
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let basic = BasicRenderer::new(&ctx).unwrap();
    for name in scenes::SCENES {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED).unwrap();
        let field = scene.particles.field(&scene.field).unwrap();
        for distance in [1.0, 8.0] {
            let perspective = scene.camera.moved_away(distance).unwrap();
            let camera = topocast::Camera {
                ortho: true,
                ..perspective
            };
            let settings = RenderSettings::for_particles(
                &scene.particles,
                camera,
                scene.transfer.clone(),
                120,
                90,
            );
            let (cpu, _) = reference::render(&scene.particles, field, &settings).unwrap();
            let mut switch_sets = exact_switch_sets().to_vec();
            switch_sets.push(TcSwitches::default());
            for switches in &switch_sets {
                let (gpu, report) = tc
                    .render(&ctx, &scene.particles, field, &settings, switches)
                    .unwrap();
                let err = metrics::compare(&gpu, &cpu).unwrap();
                // (At the tolerance: what issue 18 asks of it, as in perspective.)
                let close = if switches.lod {
                    err.frac_covered_pixels_over_3pct <= 0.01
                } else {
                    err.max_abs <= MAX_ABS
                };
                assert!(
                    close && err.psnr_db >= 45.0 && err.covered_pixels > 0,
                    "{name} {distance}x {switches:?}: {err:?}"
                );
                assert!(
                    report.fallbacks.iter().all(|f| !f.contains("cut")),
                    "{name}: {:?}",
                    report.fallbacks
                );
            }
            let (gpu, _) = basic
                .render(&ctx, &scene.particles, field, &settings)
                .unwrap();
            let err = metrics::compare(&gpu, &cpu).unwrap();
            assert!(
                err.max_abs <= MAX_ABS && err.psnr_db >= 45.0,
                "{name} {distance}x basic: {err:?}"
            );
            let persp = RenderSettings {
                camera: perspective,
                ..settings.clone()
            };
            // (From afar the two views draw near: compared at 1x.)
            if distance == 1.0 {
                let (seen, _) = reference::render(&scene.particles, field, &persp).unwrap();
                let err = metrics::compare(&seen, &cpu).unwrap();
                assert!(
                    err.max_abs > 0.1,
                    "{name}: the orthographic view looks like the perspective one: {err:?}"
                );
            }
        }
    }
    common::assert_validation_clean(&ctx);
}

/// The largest jump of `img`'s error against `truth` between neighbouring
/// pixels that `truth` covers, across packet borders (every `stride` pixels)
/// and inside packets ([`seam_jumps`] of the error image).
fn error_seam_jumps(
    img: &topocast::render::Image,
    truth: &topocast::render::Image,
    stride: usize,
) -> (f32, f32) {
    let mut error = img.clone();
    for (e, t) in error.pixels.iter_mut().zip(&truth.pixels) {
        // (Pixels the truth leaves empty drop out: NaN, refused below.)
        *e = if t[3] >= 0.05 {
            std::array::from_fn(|c| e[c] - t[c])
        } else {
            [f32::NAN; 4]
        };
    }
    let (across, inside, _) = seam_jumps(&error, stride, |a, b| !a[0].is_nan() && !b[0].is_nan());
    (across, inside)
}

#[test]
fn no_seam_where_lod_levels_change() {
    // On a smooth field, slabs side by side may read different levels: the
    // footprint rule alone (tolerance infinity) changes the level with
    // distance across the view. LOD's error must not jump across a packet
    // border by more than a display level beyond what it does inside. The
    // default tolerance reads no LOD here but spaces samples, subgroup by
    // subgroup: its error must not jump either.
    // (Packets that alternate levels, a test of this test, jump 0.27 against
    // 0.20. A loose tolerance spaces some subgroups' slabs 4 steps apart and
    // their neighbours' 2, and leaves a seam this test would refuse: at 96
    // px, tolerance 0.3 or 0.5, the error jumps 0.1264 across against 0.1223
    // inside; tolerance 1 reads LOD everywhere and jumps 0.119 against 0.209.)
    let ctx = common::gpu();
    let tc = TcRenderer::new(&ctx).unwrap();
    let (set, q, camera) = lattice(|p| p[0] / 0.95);
    let tf = topocast::TransferFunction::preset("viridis", [0.0, 1.0]).unwrap();
    let cases = [
        (48, 0.0, f32::INFINITY),
        (96, 1.0, f32::INFINITY),
        (96, 0.0, topocast::render::tc::DEFAULT_TOLERANCE),
    ];
    for (size, lod_bias, tolerance) in cases {
        let settings = RenderSettings::for_particles(&set, camera, tf.clone(), size, size);
        let switches = TcSwitches {
            lod_bias,
            tolerance,
            ..TcSwitches::default()
        };
        let (img, report) = tc.render(&ctx, &set, &q, &settings, &switches).unwrap();
        let work = report.work.unwrap();
        assert!(
            work.coarse_samples > 0 && work.coarse_samples < work.samples,
            "{size} px, tolerance {tolerance}: some slabs coarser, some at the leaves: {work:?}"
        );
        let (cpu, _) = reference::render(&set, &q, &settings).unwrap();
        let (across, inside) = error_seam_jumps(&img, &cpu, tc.shape.edge as usize);
        assert!(
            across <= inside + 1.0 / 255.0,
            "{size} px, tolerance {tolerance}: LOD's error jumps {across} across packet borders, {inside} inside"
        );
    }
    common::assert_validation_clean(&ctx);
}
