//! The stability suite at CI scale (src/app/stability.rs): every method in every
//! regime where an assumption breaks, judged against the f64 reference. A
//! cell that is wrong without saying so, a non-finite pixel, or a validation
//! message (core and synchronization) fails the test.

mod common;

use topocast::app::stability::{self, Outcome, Scale, EXACT_RMSE_BOUND};
use topocast::render::basic::BasicRenderer;
use topocast::render::reference;
use topocast::render::tc::{TcRenderer, TcSwitches};
use topocast::{Interpolant, Kernel};

#[test]
fn every_method_in_every_regime_holds_its_bound_or_says_why() {
    let ctx = common::gpu();
    let report = stability::run(&ctx, Scale::Ci, 1, |_, _| {}).unwrap();
    let failed: Vec<String> = report
        .failures()
        .iter()
        .map(|c| {
            format!(
                "{} / {}: {:?} {:?}",
                c.regime, c.method, c.error, c.fallbacks
            )
        })
        .collect();
    assert!(
        failed.is_empty(),
        "wrong without a fallback:\n{}",
        failed.join("\n")
    );
    let methods = stability::variants().len();
    for r in &report.regimes {
        assert_eq!(r.cells.len(), methods, "{}: every method ran", r.name);
        for c in &r.cells {
            // No input takes a method down: every cell rendered (none refused here).
            assert_ne!(
                c.outcome,
                Outcome::ErrorRaised,
                "{} / {}: {:?}",
                r.name,
                c.method,
                c.message
            );
        }
        // Every method's passes keep every batch under lavapipe's limit (the
        // canary never fires): basic resumes between rays' cells, tc between
        // slabs and, in a slab too large for one pass, between rounds.
        for c in &r.cells {
            assert!(
                c.fallbacks.iter().all(|f| !f.contains("may be wrong")),
                "{} / {}: {:?}",
                r.name,
                c.method,
                c.fallbacks
            );
        }
        // The exact methods are exact everywhere.
        for exact in ["basic", "tc --no-lod"] {
            let c = report.cell(&r.name, exact).unwrap();
            let rmse = c.error.as_ref().unwrap().rmse;
            assert!(
                rmse <= EXACT_RMSE_BOUND,
                "{} / {exact}: RMSE {rmse}",
                r.name
            );
        }
    }
    // Where the basic grid's cells hold far more than a pass allows, basic resumes (exactly).
    let dense = report.cell("dense-leaf", "basic").unwrap();
    assert!(
        dense.fallbacks.iter().any(|f| f.contains("passes")),
        "{:?}",
        dense.fallbacks
    );
    // From afar tc approximates (coarser spacing, or LOD where the
    // tolerance allows it), and says so.
    let far = report.cell("camera-far", "tc").unwrap();
    assert!(
        far.fallbacks
            .iter()
            .any(|f| f.contains("LOD") || f.contains("steps apart")),
        "{:?}",
        far.fallbacks
    );
    // The markdown names every regime and the device.
    let md = report.markdown();
    for r in &report.regimes {
        assert!(md.contains(&format!("| {} |", r.name)), "{}", r.name);
    }
    assert!(md.contains(&report.device));
    common::assert_validation_clean(&ctx);
}

/// The dense leaf at full size, tc without the influence cache: the nodes over
/// the cluster are home to its particles but hold no LOD particle, so a
/// coarser level would drop what lies below them. The tolerance's check
/// refuses such a node (an empty LOD list fails it), and the cell renders at
/// the leaves within the adaptive spacing's error.
#[test]
fn a_node_without_lod_particles_is_never_read_as_lod() {
    let ctx = common::gpu();
    let report =
        stability::run_only(&ctx, Scale::Full, 1, &["dense-leaf".to_string()], |_, _| {}).unwrap();
    let cell = report
        .cell("dense-leaf", "tc --no-influence-cache")
        .unwrap();
    assert!(
        cell.fallbacks.iter().all(|f| !f.contains("LOD particles")),
        "{:?}",
        cell.fallbacks
    );
    let exact_tc = report.cell("dense-leaf", "tc").unwrap();
    let (a, b) = (
        cell.error.as_ref().unwrap(),
        exact_tc.error.as_ref().unwrap(),
    );
    assert!(
        (a.rmse - b.rmse).abs() <= 1e-6 && a.frac_covered_pixels_over_3pct == 0.0,
        "without the influence cache {a:?}, with it {b:?}"
    );
    common::assert_validation_clean(&ctx);
}

/// Shepard normalisation's edge artefact (SPLASH warns of it): a constant
/// field keeps its full value out to the last support, where the SPH
/// interpolant falls off; and the soft edge is what topocast renders by default.
#[test]
fn free_surface_shows_the_shepard_artefact_and_the_sph_alternative() {
    let spacing = 0.1f32;
    let h = 2.2 * spacing;
    let mut set = topocast::data::particles::ParticleSet::default();
    for k in 0..11 {
        for j in 0..11 {
            for i in 0..11 {
                set.positions
                    .push([i as f32 * spacing, j as f32 * spacing, k as f32 * spacing]);
                set.support.push(h);
            }
        }
    }
    let n = set.len();
    set.fields.push(("value".into(), vec![1.0; n]));
    set.fields
        .push(("mass".into(), vec![1000.0 * spacing.powi(3); n]));
    set.fields.push(("density".into(), vec![1000.0; n]));
    let values = set.field("value").unwrap().to_vec();
    let shepard =
        reference::ReferenceField::new(&set, &values, Kernel::default(), Interpolant::Shepard);
    let sph = reference::ReferenceField::new(&set, &values, Kernel::default(), Interpolant::Sph);
    let outside = |d: f64| glam::DVec3::new(1.0 + d * h as f64, 0.5, 0.5);
    // Half a support outside the last layer: Shepard still says 1, SPH about 0.1.
    let s = shepard.value(outside(0.5)).unwrap();
    let p = sph.value(outside(0.5)).unwrap();
    assert!((s - 1.0).abs() < 1e-9, "Shepard {s}");
    assert!(p < 0.2, "SPH {p}");
    // Inside, both reproduce the constant (SPH to its discretisation error).
    let inside = glam::DVec3::new(0.5, 0.5, 0.5);
    assert!((shepard.value(inside).unwrap() - 1.0).abs() < 1e-9);
    let v = sph.value(inside).unwrap();
    assert!((v - 1.0).abs() < 0.05, "SPH inside {v}");
}

/// The same input renders bit-identically on repeated runs (fresh renderers,
/// the same device), for every GPU method.
#[test]
fn repeated_renders_are_bit_identical() {
    let ctx = common::gpu();
    let scene = topocast::sim::scenes::dam_at(topocast::sim::scenes::DEFAULT_SEED, 3.0);
    let values = scene.particles.field(&scene.field).unwrap().to_vec();
    let settings = topocast::render::RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        96,
        72,
    )
    .with_edge(topocast::render::Edge::Soft, &scene.particles);
    let bits = |img: &topocast::Image| -> Vec<u32> {
        img.pixels
            .iter()
            .flat_map(|p| p.iter().map(|c| c.to_bits()))
            .collect()
    };
    let basic = |_: ()| {
        let r = BasicRenderer::new(&ctx).unwrap();
        bits(
            &r.render(&ctx, &scene.particles, &values, &settings)
                .unwrap()
                .0,
        )
    };
    assert_eq!(basic(()), basic(()), "basic differs between runs");
    for switches in TcSwitches::table1() {
        let tc = |_: ()| {
            let r = TcRenderer::new(&ctx).unwrap();
            bits(
                &r.render(&ctx, &scene.particles, &values, &settings, &switches)
                    .unwrap()
                    .0,
            )
        };
        assert_eq!(tc(()), tc(()), "{} differs between runs", switches.label());
    }
    common::assert_validation_clean(&ctx);
}

/// The sub-pixel rule: isolated particles far below a pixel are missed by
/// every ray; grown to a pixel footprint, none is.
#[test]
fn the_sub_pixel_rule_leaves_no_particle_between_rays() {
    let set = topocast::sim::scenes::random_set(2000, 0.004, 0.004, 86);
    let mut settings = topocast::render::RenderSettings::for_particles(
        &set,
        set.three_quarter_view(),
        topocast::data::transfer::TransferFunction::preset("coolwarm", [0.0, 1.0]).unwrap(),
        64,
        48,
    );
    settings.camera = settings.camera.moved_away(4.0).unwrap();
    let before = stability::missed_by_every_ray(&set, &settings).unwrap();
    assert!(before > set.len() / 2, "{before} missed");
    let grown = set
        .with_min_support_pixels(&settings.camera, settings.height, 1.0)
        .unwrap();
    assert_eq!(
        stability::missed_by_every_ray(&grown, &settings).unwrap(),
        0
    );
    // Near particles keep their support.
    let near = set
        .with_min_support_pixels(&settings.camera, settings.height, 0.0)
        .unwrap();
    assert_eq!(near.support, set.support);
}
