//! The field of eq. (1): kernels with compact support h and the two
//! interpolants. The GLSL twin is `glsl/shared/kernels.glsl` and
//! `glsl/field/grid_gather.glsl`; this f64 version is the ground truth.

use std::f64::consts::PI;

/// The SPH smoothing kernel W(r, h), normalised in 3D with compact support h.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Wendland C2 (3D): 21 / (2 pi h^3) (1 - q)^4 (1 + 4 q).
    #[default]
    WendlandC2,
    /// Cubic spline M4 (3D) with support h.
    CubicSpline,
}

impl Kernel {
    /// The kernel code the shaders read (`image.z` in `glsl/shared/types.glsl`):
    /// 0 Wendland C2, 1 cubic spline.
    pub fn gpu_id(self) -> u32 {
        match self {
            Kernel::WendlandC2 => 0,
            Kernel::CubicSpline => 1,
        }
    }

    /// W(r, h); zero for r >= h.
    pub fn weight(self, r: f64, h: f64) -> f64 {
        let q = r / h;
        if !(q < 1.0) {
            return 0.0;
        }
        let inv_h3 = 1.0 / (h * h * h);
        match self {
            Kernel::WendlandC2 => {
                let t = 1.0 - q;
                21.0 / (2.0 * PI) * inv_h3 * t * t * t * t * (1.0 + 4.0 * q)
            }
            Kernel::CubicSpline => {
                let c = 8.0 / PI * inv_h3;
                if q < 0.5 {
                    c * (1.0 - 6.0 * q * q + 6.0 * q * q * q)
                } else {
                    let t = 1.0 - q;
                    c * 2.0 * t * t * t
                }
            }
        }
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
