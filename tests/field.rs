//! The field model on the CPU: kernels, interpolants, lattice reproduction.

use glam::DVec3;
use topocast::data::field::{Interpolant, Kernel};
use topocast::render::reference::ReferenceField;
use topocast::ParticleSet;

/// 4 pi integral of r^2 W(r, h) over [0, h] by composite Gauss-Legendre
/// (5 points on 2000 panels; the cubic spline's kink at h/2 is a panel edge).
fn kernel_integral(kernel: Kernel, h: f64) -> f64 {
    let nodes = [
        0.0,
        -0.5384693101056831,
        0.5384693101056831,
        -0.906_179_845_938_664,
        0.906_179_845_938_664,
    ];
    let weights = [
        0.5688888888888889,
        0.4786286704993665,
        0.4786286704993665,
        0.2369268850561891,
        0.2369268850561891,
    ];
    let panels = 2000;
    let mut total = 0.0;
    for p in 0..panels {
        let a = h * p as f64 / panels as f64;
        let b = h * (p + 1) as f64 / panels as f64;
        for (x, w) in nodes.iter().zip(weights) {
            let r = 0.5 * (a + b) + 0.5 * (b - a) * x;
            total += 0.5 * (b - a) * w * 4.0 * std::f64::consts::PI * r * r * kernel.weight(r, h);
        }
    }
    total
}

#[test]
fn each_kernel_integrates_to_one() {
    for kernel in Kernel::ALL {
        for h in [1e-3, 0.1, 1.0, 37.5] {
            let i = kernel_integral(kernel, h);
            assert!(
                (i - 1.0).abs() < 1e-6,
                "{kernel:?} with h = {h} integrates to {i}"
            );
        }
    }
}

#[test]
fn kernels_vanish_at_and_beyond_the_support() {
    for kernel in Kernel::ALL {
        assert_eq!(kernel.weight(1.0, 1.0), 0.0);
        assert_eq!(kernel.weight(2.0, 1.0), 0.0);
        assert!(kernel.weight(0.999, 1.0) > 0.0);
        assert!(kernel.weight(0.0, 1.0) > kernel.weight(0.5, 1.0));
    }
}

/// A cubic lattice of spacing s with support h and a given field.
pub fn lattice(n: usize, s: f32, h: f32, value: impl Fn([f32; 3]) -> f32) -> ParticleSet {
    let mut set = ParticleSet::default();
    let mut field = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i as f32 * s, j as f32 * s, k as f32 * s];
                set.positions.push(p);
                set.support.push(h);
                field.push(value(p));
            }
        }
    }
    let count = set.len();
    set.fields.push(("q".into(), field));
    set.fields
        .push(("mass".into(), vec![1000.0 * s * s * s; count]));
    set.fields.push(("density".into(), vec![1000.0; count]));
    set
}

#[test]
fn uniform_lattice_reproduces_a_constant_field_in_the_interior() {
    let (n, s) = (16usize, 0.1f32);
    for kernel in Kernel::ALL {
        // The SPH interpolant needs enough neighbours to be a partition of unity.
        let set = lattice(n, s, 4.0 * s, |_| 2.5);
        let q = set.field("q").unwrap().to_vec();
        for interpolant in [Interpolant::Shepard, Interpolant::Sph] {
            let f = ReferenceField::new(&set, &q, kernel, interpolant);
            let mut worst = 0.0f64;
            // Interior points: at least one support away from the lattice's faces.
            for a in 0..40 {
                let t = a as f64 / 39.0;
                let x = DVec3::new(
                    0.45 + 0.6 * t,
                    0.45 + 0.6 * (1.0 - t),
                    0.45 + 0.6 * (t * 7.0).fract(),
                );
                let v = f.value(x).expect("interior point is covered");
                worst = worst.max((v - 2.5).abs() / 2.5);
            }
            assert!(
                worst < 1e-3,
                "{kernel:?}/{interpolant:?}: relative error {worst}"
            );
        }
    }
}

#[test]
fn uncovered_points_are_empty_not_nan() {
    let set = lattice(4, 0.1, 0.15, |p| p[0]);
    let q = set.field("q").unwrap().to_vec();
    let f = ReferenceField::new(&set, &q, Kernel::WendlandC2, Interpolant::Shepard);
    assert_eq!(f.value(DVec3::new(5.0, 5.0, 5.0)), None);
    assert!(f.value(DVec3::new(0.15, 0.15, 0.15)).is_some());
    let empty = ParticleSet::default();
    let f = ReferenceField::new(&empty, &[], Kernel::WendlandC2, Interpolant::Shepard);
    assert_eq!(f.value(DVec3::ZERO), None);
}

/// F(u) by composite Simpson's rule on 200,000 panels in s: slow, simple and
/// independent of the Gauss-Legendre pieces of `ColumnKernel::exact`.
fn column_by_simpson(kernel: Kernel, u: f64) -> f64 {
    if u >= 1.0 {
        return 0.0;
    }
    let end = (1.0 - u).sqrt();
    let n = 200_000;
    let d = end / n as f64;
    let f = |s: f64| kernel.shape((u + s * s).sqrt());
    let mut sum = f(0.0) + f(end);
    for i in 1..n {
        sum += f(i as f64 * d) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    2.0 * sum * d / 3.0
}

#[test]
fn column_kernels_are_the_line_of_sight_integral_to_1e6_and_integrate_to_one() {
    use topocast::data::field::ColumnKernel;
    for kernel in Kernel::ALL {
        let column = ColumnKernel::new(kernel);
        let norm = kernel.norm();
        let peak = norm * ColumnKernel::exact(kernel, 0.0);
        // The quadrature against an independent one, where the integrand bends.
        for u in [
            0.0, 1e-9, 1e-6, 1e-4, 0.01, 0.04, 0.11, 0.36, 0.5, 0.8, 0.99, 0.999999,
        ] {
            let (a, b) = (ColumnKernel::exact(kernel, u), column_by_simpson(kernel, u));
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "{kernel:?}: F({u}) = {a} by Gauss-Legendre, {b} by Simpson"
            );
        }
        // The table between its points (the worst place for interpolation).
        let mut worst = 0f64;
        let mut state = 12345u64;
        for i in 0..4000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = (state >> 11) as f64 / (1u64 << 53) as f64;
            // Half the points near u = 0, where F bends most.
            let u = if i % 2 == 0 { r } else { r * r * r * 1e-2 };
            let err = (column.normalised_column(u) - norm * ColumnKernel::exact(kernel, u)).abs();
            worst = worst.max(err / peak);
        }
        assert!(
            worst <= 1e-6,
            "{kernel:?}: the table is {worst:e} of Y(0) off"
        );
        assert_eq!(column.normalised_column(1.0), 0.0);
        assert_eq!(column.normalised_column(1.5), 0.0);
        // Over the plane, Y integrates to 1: 2 pi int R Y dR = pi int norm F(u) du (h = 1).
        let n = ColumnKernel::INTERVALS;
        let total: f64 = (0..n)
            .map(|i| 0.5 * (column.table[i] + column.table[i + 1]) / n as f64)
            .sum::<f64>()
            * std::f64::consts::PI;
        assert!(
            (total - 1.0).abs() < 1e-6,
            "{kernel:?}: the column kernel integrates to {total}"
        );
        // And Y(R, h) scales as 1 / h^2.
        let (y1, y2) = (column.weight(0.09, 1.0), column.weight(0.36, 2.0));
        assert!((y1 - 4.0 * y2).abs() < 1e-12 * y1);
    }
}
