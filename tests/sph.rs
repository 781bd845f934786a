//! The GPU SPH solver (issue 6): against its CPU twin, over long runs, and
//! where it must stop.

mod common;

use topocast::scenes;
use topocast::sph::{CpuSim, SphPipelines, Simulation};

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
        assert!(diff < 1e-3 * setup.spacing, "{name}: positions differ by {diff}");
        assert!(value_diff < 1e-4, "{name}: concentrations differ by {value_diff}");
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
    // Twice the default spacing (about 16k particles) keeps the test short;
    // the time step follows the spacing (CFL), so 1000 steps span 2.7 s.
    let scene = scenes::dam_at(scenes::DEFAULT_SEED, 2.0);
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
    assert!(set.field("concentration").unwrap().iter().all(|c| c.is_finite()));
    // Inside the tank, and the fluid has collapsed from its 0.45 m column.
    let top = set.positions.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
    assert!(set.positions.iter().all(|p| (-0.01..=1.01).contains(&p[0]) && (-0.01..=0.41).contains(&p[2]) && p[1] >= -0.01));
    assert!(top < 0.45, "highest particle at {top}");
    common::assert_validation_clean(&ctx);
}
