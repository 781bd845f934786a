//! The field of eq. (1): kernels with compact support h and the two
//! interpolants. The GLSL twin is `glsl/shared/kernels.glsl` and
//! `glsl/field/grid_gather.glsl`; this f64 version is the ground truth.

use std::f64::consts::PI;

/// The SPH smoothing kernel W(r, h), normalised in 3D with compact support h
/// (topocast's h is the support radius; [`Kernel::support_factor`] converts
/// a code's smoothing length). With u = r / h < 1, each is norm / h^3 * shape(u):
///
/// | kernel | norm | shape(u) |
/// |---|---|---|
/// | Wendland C2 | 21 / (2 pi) | (1-u)^4 (1+4u) |
/// | Wendland C4 | 495 / (32 pi) | (1-u)^6 (1+6u+35/3 u^2) |
/// | Wendland C6 | 1365 / (64 pi) | (1-u)^8 (1+8u+25u^2+32u^3) |
/// | M4 cubic | 8 / pi | 1-6u^2+6u^3 (u < 1/2), 2(1-u)^3 |
/// | M5 quartic | 2.5^3 / (20 pi) | (2.5-s)^4 - 5(1.5-s)^4 + 10(0.5-s)^4, s = 2.5u, negative bases dropped |
/// | M6 quintic | 3^3 / (120 pi) | (3-s)^5 - 6(2-s)^5 + 15(1-s)^5, s = 3u, negative bases dropped |
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Wendland C2 (3D): 21 / (2 pi h^3) (1 - q)^4 (1 + 4 q).
    #[default]
    WendlandC2,
    /// Cubic spline M4 (3D) with support h.
    CubicSpline,
    /// Quartic spline M5 (3D): support 2.5 smoothing lengths.
    QuarticSpline,
    /// Quintic spline M6 (3D): support 3 smoothing lengths.
    QuinticSpline,
    /// Wendland C4 (3D): 495 / (32 pi h^3) (1 - q)^6 (1 + 6 q + 35/3 q^2).
    WendlandC4,
    /// Wendland C6 (3D): 1365 / (64 pi h^3) (1 - q)^8 (1 + 8 q + 25 q^2 + 32 q^3).
    WendlandC6,
}

impl Kernel {
    /// Every kernel, in the order of their GPU codes.
    pub const ALL: [Kernel; 6] = [
        Kernel::WendlandC2,
        Kernel::CubicSpline,
        Kernel::QuarticSpline,
        Kernel::QuinticSpline,
        Kernel::WendlandC4,
        Kernel::WendlandC6,
    ];

    /// The kernel code the shaders read (`image.z` in `glsl/shared/types.glsl`,
    /// the `KERNEL_*` constants of `glsl/shared/kernels.glsl`).
    pub fn gpu_id(self) -> u32 {
        match self {
            Kernel::WendlandC2 => 0,
            Kernel::CubicSpline => 1,
            Kernel::QuarticSpline => 2,
            Kernel::QuinticSpline => 3,
            Kernel::WendlandC4 => 4,
            Kernel::WendlandC6 => 5,
        }
    }

    /// Support radius over smoothing length in Phantom's and SPLASH's
    /// convention: M4 2, M5 2.5, M6 3, the Wendland kernels 2
    /// (`--h-means smoothing-length` multiplies a file's h by it).
    pub fn support_factor(self) -> f64 {
        match self {
            Kernel::CubicSpline => 2.0,
            Kernel::QuarticSpline => 2.5,
            Kernel::QuinticSpline => 3.0,
            Kernel::WendlandC2 | Kernel::WendlandC4 | Kernel::WendlandC6 => 2.0,
        }
    }

    /// norm in W = norm / h^3 * shape(r / h).
    pub fn norm(self) -> f64 {
        match self {
            Kernel::WendlandC2 => 21.0 / (2.0 * PI),
            Kernel::CubicSpline => 8.0 / PI,
            Kernel::QuarticSpline => 2.5f64.powi(3) / (20.0 * PI),
            Kernel::QuinticSpline => 27.0 / (120.0 * PI),
            Kernel::WendlandC4 => 495.0 / (32.0 * PI),
            Kernel::WendlandC6 => 1365.0 / (64.0 * PI),
        }
    }

    /// shape(u), u = r / h: zero for u >= 1.
    pub fn shape(self, u: f64) -> f64 {
        if !(u < 1.0) {
            return 0.0;
        }
        let t = 1.0 - u;
        let pos = |x: f64| x.max(0.0);
        match self {
            Kernel::WendlandC2 => t.powi(4) * (1.0 + 4.0 * u),
            Kernel::CubicSpline => {
                if u < 0.5 {
                    1.0 - 6.0 * u * u + 6.0 * u * u * u
                } else {
                    2.0 * t * t * t
                }
            }
            Kernel::QuarticSpline => {
                let s = 2.5 * u;
                pos(2.5 - s).powi(4) - 5.0 * pos(1.5 - s).powi(4) + 10.0 * pos(0.5 - s).powi(4)
            }
            Kernel::QuinticSpline => {
                let s = 3.0 * u;
                pos(3.0 - s).powi(5) - 6.0 * pos(2.0 - s).powi(5) + 15.0 * pos(1.0 - s).powi(5)
            }
            Kernel::WendlandC4 => t.powi(6) * (1.0 + 6.0 * u + 35.0 / 3.0 * u * u),
            Kernel::WendlandC6 => t.powi(8) * (1.0 + 8.0 * u + 25.0 * u * u + 32.0 * u * u * u),
        }
    }

    /// W(r, h); zero for r >= h.
    pub fn weight(self, r: f64, h: f64) -> f64 {
        let q = r / h;
        if !(q < 1.0) {
            return 0.0;
        }
        self.norm() / (h * h * h) * self.shape(q)
    }
}

/// How the kernel-weighted particle values are combined into the field.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Interpolant {
    /// Eq. (1): sum q_i W / sum W. Empty where sum W = 0.
    #[default]
    Shepard,
    /// The standard SPH interpolant sum (m_i / rho_i) q_i W (needs mass and
    /// density). Still empty where no support covers the point.
    Sph,
}

impl Interpolant {
    /// The interpolant code the shaders read (`image.w` in `glsl/shared/types.glsl`):
    /// 0 Shepard, 1 SPH.
    pub fn gpu_id(self) -> u32 {
        match self {
            Interpolant::Shepard => 0,
            Interpolant::Sph => 1,
        }
    }
}

/// Running sums of eq. (1) at one point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FieldSum {
    /// sum q_i W_i (Shepard) or sum V_i q_i W_i (SPH).
    pub numerator: f64,
    /// sum W_i.
    pub denominator: f64,
}

impl FieldSum {
    /// The (numerator, denominator) pair a GPU sampling kernel writes.
    pub fn from_gpu(sum: [f32; 2]) -> Self {
        FieldSum {
            numerator: sum[0] as f64,
            denominator: sum[1] as f64,
        }
    }

    /// The field value, or `None` where no particle's support covers the point.
    pub fn value(&self, interpolant: Interpolant) -> Option<f64> {
        if !(self.denominator > 0.0) {
            return None;
        }
        Some(match interpolant {
            Interpolant::Shepard => self.numerator / self.denominator,
            Interpolant::Sph => self.numerator,
        })
    }
}

/// The kernel integrated along a line of sight, for column projections:
/// `Y(R, h) = integral W(sqrt(R^2 + z^2), h) dz = norm / h^2 * F(R^2 / h^2)`,
/// with `F(u) = 2 * integral_0^sqrt(1-u) shape(sqrt(u + s^2)) ds`, zero for
/// `u >= 1`. [`ColumnKernel::exact`] integrates F by Gauss-Legendre
/// quadrature on the pieces where the integrand is smooth; the table
/// samples it at [`ColumnKernel::INTERVALS`] + 1 equal steps of u (squared
/// distances: no square root per pair) and interpolates linearly, within
/// 1e-6 of F(0) (`tests/field.rs`). The GPU reads the same table in
/// float32, one texel per step (its start and its rise:
/// `glsl/lattice/gather.comp`, `render/lattice.rs`).
#[derive(Clone, Debug)]
pub struct ColumnKernel {
    /// The kernel it integrates.
    pub kernel: Kernel,
    /// `norm * F(u)` at `u = i / INTERVALS`, `i = 0..=INTERVALS` (the last is 0).
    pub table: Vec<f64>,
}

impl ColumnKernel {
    /// Steps of the table in u = R^2 / h^2.
    pub const INTERVALS: usize = 16384;

    /// Tabulates `kernel`'s line-of-sight integral.
    pub fn new(kernel: Kernel) -> Self {
        let n = Self::INTERVALS;
        let norm = kernel.norm();
        let table = (0..=n)
            .map(|i| norm * Self::exact(kernel, i as f64 / n as f64))
            .collect();
        ColumnKernel { kernel, table }
    }

    /// F(u) by quadrature, to about 1e-13: 12-point Gauss-Legendre on each
    /// interval between the spline's joints, refined geometrically towards
    /// s = 0, where q = sqrt(u + s^2) bends sharply for small u.
    pub fn exact(kernel: Kernel, u: f64) -> f64 {
        if !(u < 1.0) {
            return 0.0;
        }
        let u = u.max(0.0);
        let end = (1.0 - u).sqrt();
        let joints: &[f64] = match kernel {
            Kernel::CubicSpline => &[0.5],
            Kernel::QuarticSpline => &[0.2, 0.6],
            Kernel::QuinticSpline => &[1.0 / 3.0, 2.0 / 3.0],
            _ => &[],
        };
        let mut cuts = vec![0.0, end];
        cuts.extend(
            joints
                .iter()
                .filter(|q| *q * *q > u)
                .map(|q| (q * q - u).sqrt()),
        );
        let mut s = u.sqrt();
        while s > 0.0 && s < end {
            cuts.push(s);
            s *= 2.0;
        }
        let mut s = u.sqrt() * 0.5;
        while s > 1e-9 * end {
            cuts.push(s);
            s *= 0.5;
        }
        cuts.sort_by(f64::total_cmp);
        let (nodes, weights) = gauss_legendre_12();
        let mut sum = 0.0;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b <= a {
                continue;
            }
            let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
            for (x, wt) in nodes.iter().zip(weights) {
                let s = mid + half * x;
                sum += half * wt * kernel.shape((u + s * s).sqrt());
            }
        }
        2.0 * sum
    }

    /// `norm * F(u)` from the table (linear interpolation), zero for u >= 1.
    pub fn normalised_column(&self, u: f64) -> f64 {
        if !(u < 1.0) {
            return 0.0;
        }
        let x = u.max(0.0) * Self::INTERVALS as f64;
        let i = (x as usize).min(Self::INTERVALS - 1);
        let f = x - i as f64;
        self.table[i] * (1.0 - f) + self.table[i + 1] * f
    }

    /// Y(R, h) from `R^2`: the column weight of a particle with support h.
    pub fn weight(&self, r2: f64, h: f64) -> f64 {
        self.normalised_column(r2 / (h * h)) / (h * h)
    }

    /// The table as float32 (the GPU's texels).
    pub fn table_f32(&self) -> Vec<f32> {
        self.table.iter().map(|v| *v as f32).collect()
    }
}

/// Nodes and weights of 12-point Gauss-Legendre quadrature on [-1, 1],
/// by Newton's method on the Legendre polynomial.
fn gauss_legendre_12() -> ([f64; 12], [f64; 12]) {
    const N: usize = 12;
    let mut nodes = [0.0; N];
    let mut weights = [0.0; N];
    for i in 0..N {
        let mut x = (PI * (i as f64 + 0.75) / (N as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            // P_N(x) and its derivative by the three-term recurrence.
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=N {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = N as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        nodes[i] = x;
        weights[i] = 2.0 / ((1.0 - x * x) * dp * dp);
    }
    (nodes, weights)
}
