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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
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
