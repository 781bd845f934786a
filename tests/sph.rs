//! The GPU SPH solver (issue 6): against its CPU twin, over long runs, and
//! where it must stop.

mod common;

use topocast::app::simulate::{self, SimulateOptions};
use topocast::render::tc::{TcRenderer, TcSwitches};
use topocast::render::{Edge, Method, RenderSettings};
use topocast::sim::scenes;
use topocast::sim::sph::{CpuSim, Simulation, SphPipelines};
use topocast::ParticleSet;

/// Largest |a - b| over positions of live particles (both sets in slot order).
fn max_position_difference(gpu: &[[f32; 4]], cpu: &[[f32; 4]]) -> f32 {
    gpu.iter()
        .zip(cpu)
        .filter(|(g, c)| g[3] > 0.0 && c[3] > 0.0)
        .map(|(g, c)| (0..3).map(|a| (g[a] - c[a]).abs()).fold(0.0, f32::max))
        .fold(0.0, f32::max)
}

#[test]
fn gpu_steps_match_the_cpu_twin() {
    let ctx = common::gpu();
    let pipes = SphPipelines::new(&ctx).unwrap();
    for name in scenes::SCENES {
        // Coarse copies keep the all-pairs CPU twin quick.
        let scene = scenes::by_name_at(name, 3, 3.0).unwrap();
        let mut setup = scene.sim.clone();
        setup.spawn.clear(); // the twin has no emitters
        let mut sim = Simulation::new(&ctx, &scene.particles, setup.clone(), 10).unwrap();
        let mut cpu = CpuSim::new(&scene.particles, &setup);
        let steps = 3;
        sim.run(&ctx, &pipes, steps).unwrap();
        let mut cpu_worst = 0.0;
        for step in 1..=steps {
            cpu_worst = cpu.step(step);
        }
        let n = scene.particles.len();
        let gpu_pos: Vec<[f32; 4]> = ctx.read_pod(&sim.particles.pos_h, n).unwrap();
        let gpu_value: Vec<f32> = ctx.read_pod(&sim.particles.value, n).unwrap();
        let moved = gpu_pos
            .iter()
            .zip(&scene.particles.positions)
            .map(|(g, p)| (0..3).map(|a| (g[a] - p[a]).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        let diff = max_position_difference(&gpu_pos, &cpu.pos_h);
        let value_diff = gpu_value
            .iter()
            .zip(&cpu.value)
            .map(|(g, c)| (g - c).abs())
            .fold(0.0, f32::max);
        let report = sim.report(&ctx).unwrap();
        println!(
            "{name}: {n} particles, moved up to {moved:.2e} m, GPU - CPU {diff:.2e} m, concentration {value_diff:.2e}, compression GPU {:.2e} CPU {cpu_worst:.2e}",
            report.max_compression
        );
        assert!(moved > 1e-4, "{name}: the fluid should move ({moved})");
        // f32 sums in another order: agreement far below the spacing.
        assert!(
            diff < 1e-3 * setup.spacing,
            "{name}: positions differ by {diff}"
        );
        assert!(
            value_diff < 1e-4,
            "{name}: concentrations differ by {value_diff}"
        );
        let gpu_live = gpu_pos.iter().filter(|p| p[3] > 0.0).count();
        let cpu_live = cpu.pos_h.iter().filter(|p| p[3] > 0.0).count();
        assert_eq!(gpu_live, cpu_live, "{name}: live particles");
        assert_eq!(cpu.bad_step, None);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn dam_keeps_every_particle_over_1000_steps() {
    let ctx = common::gpu();
    let pipes = SphPipelines::new(&ctx).unwrap();
    // 2.5 x the default spacing (about 9k particles) keeps the test short;
    // the time step follows the spacing (CFL), so 1000 steps span 3.4 s.
    let scene = scenes::dam_at(scenes::DEFAULT_SEED, 2.5);
    let n = scene.particles.len() as u32;
    let mut sim = Simulation::new(&ctx, &scene.particles, scene.sim.clone(), 1000).unwrap();
    let start = std::time::Instant::now();
    let report = sim.run(&ctx, &pipes, 1000).unwrap();
    println!(
        "dam, {n} particles, 1000 steps of {:.2e} s in {:.1} s: {report:?}",
        scene.sim.dt,
        start.elapsed().as_secs_f64()
    );
    assert_eq!(report.particles, n, "particles inside the domain");
    assert_eq!(report.lost, 0);
    assert_eq!(report.sunk, 0);
    let set = sim.read_particles(&ctx).unwrap();
    assert_eq!(set.len(), n as usize);
    assert!(set.positions.iter().flatten().all(|x| x.is_finite()));
    assert!(set
        .field("concentration")
        .unwrap()
        .iter()
        .all(|c| c.is_finite()));
    // Inside the tank, and the fluid has collapsed from its 0.45 m column.
    let top = set.positions.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
    assert!(set.positions.iter().all(|p| (-0.01..=1.01).contains(&p[0])
        && (-0.01..=0.41).contains(&p[2])
        && p[1] >= -0.01));
    assert!(top < 0.45, "highest particle at {top}");
    common::assert_validation_clean(&ctx);
}

#[test]
fn tsensor_outlet_mixes_the_two_inflows() {
    let ctx = common::gpu();
    let pipes = SphPipelines::new(&ctx).unwrap();
    let scene = scenes::tsensor_at(scenes::DEFAULT_SEED, 2.0);
    // Long enough for the mixed front (y = -0.35 at t = 0, about 1 m/s) to pass the outlet's end.
    let steps = (0.9 / scene.sim.dt).ceil() as u32;
    let mut sim = Simulation::new(&ctx, &scene.particles, scene.sim.clone(), steps).unwrap();
    let report = sim.run(&ctx, &pipes, steps).unwrap();
    println!("tsensor, {steps} steps: {report:?}");
    assert_eq!(report.lost, 0, "no particle leaves through a wall");
    assert!(
        report.emitted > 0 && report.sunk > 0,
        "fluid flows in and out"
    );
    let set = sim.read_particles(&ctx).unwrap();
    let c = set.field("concentration").unwrap();
    let (left, right) = (0.0f32, 1.0f32); // the inflows' concentrations
    let outlet: Vec<f32> = set
        .positions
        .iter()
        .zip(c)
        .filter(|(p, _)| (-0.95..=-0.8).contains(&p[1]))
        .map(|(_, c)| *c)
        .collect();
    assert!(
        outlet.len() > 50,
        "{} particles near the outlet",
        outlet.len()
    );
    let mean = outlet.iter().sum::<f32>() / outlet.len() as f32;
    let above = outlet.iter().filter(|c| **c > 0.5).count() as f32 / outlet.len() as f32;
    println!(
        "outlet: {} particles, mean concentration {mean:.3}, {:.0} % above 0.5",
        outlet.len(),
        100.0 * above
    );
    assert!(
        c.iter().all(|v| (left - 1e-3..=right + 1e-3).contains(v)),
        "diffusion keeps the concentration within the inflows'"
    );
    // Both streams reach the outlet: its mean lies well inside the inflows' values.
    assert!(
        mean > left + 0.25 * (right - left) && mean < right - 0.25 * (right - left),
        "mean {mean}"
    );
    assert!((0.2..=0.8).contains(&above), "share above 0.5: {above}");
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_non_finite_step_stops_the_run_naming_the_step() {
    let ctx = common::gpu();
    let pipes = SphPipelines::new(&ctx).unwrap();
    let scene = scenes::dam_at(1, 4.0);
    let mut sim = Simulation::new(&ctx, &scene.particles, scene.sim.clone(), 40).unwrap();
    sim.run(&ctx, &pipes, 10).unwrap();
    sim.poison_velocity(&ctx, 7).unwrap();
    let err = sim.run(&ctx, &pipes, 5).unwrap_err().to_string();
    assert!(
        err.contains("step 11") && err.contains("non-finite"),
        "{err}"
    );
    // The bad particle was removed before any tree could read it.
    let set = sim.read_particles(&ctx).unwrap();
    assert_eq!(set.len(), scene.particles.len() - 1);
    assert!(set.positions.iter().flatten().all(|x| x.is_finite()));

    // A time step far above the CFL step: the speed check stops it.
    let mut setup = scene.sim.clone();
    setup.dt *= 50.0;
    let mut sim = Simulation::new(&ctx, &scene.particles, setup, 40).unwrap();
    let err = sim.run(&ctx, &pipes, 40).unwrap_err().to_string();
    assert!(
        err.contains("unstable at step") && err.contains("faster than"),
        "{err}"
    );
    common::assert_validation_clean(&ctx);
}

/// The frame `simulate` renders from the solver's buffers (with empty slots
/// where sinks removed particles) equals a render of the same particles read
/// back and compacted.
#[test]
fn simulated_frames_render_the_solver_buffers_like_a_loaded_set() {
    let ctx = common::gpu();
    let dir = std::env::temp_dir().join(format!("topocast-sim-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = SimulateOptions {
        scene: "tsensor".into(),
        seed: 5,
        coarsen: 2.5,
        steps: 30,
        render_every: 30,
        width: 64,
        height: 48,
        method: Method::Tc,
        switches: TcSwitches::default(),
        out_dir: Some(dir.clone()),
        save_particles: true,
        dt: None,
        camera_distance: 1.0,
        neighbour_search_runs: 1,
    };
    let result = simulate::run(&ctx, &options, |_| {}).unwrap();
    assert_eq!(result.frames.len(), 1);
    let frame = &result.frames[0];
    assert!(frame.solver.sunk > 0, "the sink made holes in the slots");
    let set = ParticleSet::load(&dir.join(frame.particle_file.as_ref().unwrap())).unwrap();
    assert_eq!(set.len(), frame.solver.particles as usize);
    let scene = scenes::tsensor_at(5, 2.5);
    let settings = RenderSettings::for_particles(
        &scene.particles,
        scene.camera,
        scene.transfer.clone(),
        64,
        48,
    )
    .with_edge(Edge::Soft, &scene.particles);
    let (image, _) = TcRenderer::new(&ctx)
        .unwrap()
        .render(
            &ctx,
            &set,
            set.field("concentration").unwrap(),
            &settings,
            &TcSwitches::default(),
        )
        .unwrap();
    let written = image::open(dir.join(frame.image.as_ref().unwrap()))
        .unwrap()
        .to_rgba8();
    let rendered = image.to_rgba8();
    let worst = written
        .as_raw()
        .iter()
        .zip(rendered.as_raw())
        .map(|(a, b)| (*a as i32 - *b as i32).abs())
        .max()
        .unwrap();
    assert!(worst <= 1, "frame and re-render differ by {worst}/255");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("frames.json")).unwrap()).unwrap();
    for key in ["simulate", "tree", "cast", "particles"] {
        assert!(
            json["frames"][0][key].is_number(),
            "frames.json frames[0].{key}"
        );
    }
    // The neighbour search measured both ways, with the same sums.
    let ns = result.neighbour_search.as_ref().unwrap();
    assert!(
        ns.grid_query > 0.0 && ns.tree_query > 0.0 && ns.grid_build > 0.0 && ns.tree_build > 0.0
    );
    assert!(
        ns.max_value_difference < 1e-4,
        "grid and octree sums differ by {}",
        ns.max_value_difference
    );
    let _ = std::fs::remove_dir_all(&dir);
    common::assert_validation_clean(&ctx);
}

#[test]
fn compaction_moves_live_particles_to_the_front_unchanged() {
    let ctx = common::gpu();
    let pipes = SphPipelines::new(&ctx).unwrap();
    let scene = scenes::tsensor_at(2, 2.5);
    let mut sim = Simulation::new(&ctx, &scene.particles, scene.sim.clone(), 400).unwrap();
    // Run until the outlet's sink has emptied a tenth of the slots.
    let mut report = sim.run(&ctx, &pipes, 25).unwrap();
    while 10 * report.sunk <= sim.particles.count && sim.step < 400 {
        let before = sim.particles.count;
        report = sim.run(&ctx, &pipes, 25).unwrap();
        assert!(sim.particles.count <= before + 25 * scene.sim.spawn.len() as u32);
    }
    let slots = sim.particles.count;
    let before = sim.read_particles(&ctx).unwrap();
    assert!(before.len() < slots as usize, "holes to compact");
    // A plan of no steps is the compaction alone.
    let plan = sim.plan_steps(0);
    ctx.submit_and_wait("compaction", |cmd| {
        sim.record_plan(&ctx, &pipes, cmd, &plan);
        Ok(())
    })
    .unwrap();
    assert_eq!(sim.particles.count as usize, before.len());
    let after = sim.read_particles(&ctx).unwrap();
    assert_eq!(after.positions, before.positions);
    assert_eq!(after.support, before.support);
    assert_eq!(after.fields, before.fields);
    let report = sim.report(&ctx).unwrap();
    assert_eq!(report.particles as usize, before.len());
    // And the run goes on from the compacted slots.
    sim.run(&ctx, &pipes, 10).unwrap();
    common::assert_validation_clean(&ctx);
}
