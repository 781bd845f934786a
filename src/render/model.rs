//! CPU twin of `glsl/shared/ray.glsl`: the sample lattice, the box test, the
//! transfer-function lookup and front-to-back compositing, in f64.

use glam::DVec3;

/// Entry and exit distance of a ray through the box `[lo, hi]`.
pub fn ray_box(origin: DVec3, dir: DVec3, lo: DVec3, hi: DVec3) -> Option<(f64, f64)> {
    if lo.x > hi.x {
        return None;
    }
    let inv = DVec3::ONE / dir;
    let t0 = (lo - origin) * inv;
    let t1 = (hi - origin) * inv;
    let tmin = t0.min(t1);
    let tmax = t0.max(t1);
    let enter = tmin.x.max(tmin.y).max(tmin.z.max(0.0));
    let exit = tmax.x.min(tmax.y.min(tmax.z));
    (exit >= enter).then_some((enter, exit))
}

/// Sample indices k (samples at t = k * step) inside `[enter, exit]`, at most `max_steps`.
pub fn sample_range(enter: f64, exit: f64, step: f64, max_steps: u32) -> (i64, i64, bool) {
    let k0 = (enter / step).ceil() as i64;
    let mut k1 = (exit / step).floor() as i64;
    let cut = k1 - k0 + 1 > max_steps as i64;
    if cut {
        k1 = k0 + max_steps as i64 - 1;
    }
    (k0, k1, cut)
}

/// The transfer-function table, the domain mapping and the step correction.
pub struct Shading<'a> {
    /// The sampled transfer function: linear RGBA entries, opacity per reference step.
    pub table: &'a [[f32; 4]],
    /// Field value mapped to the first table entry (the domain's low end).
    pub domain_lo: f64,
    /// 1 / (domain high - domain low): maps a value to 0..1 across the table.
    pub inv_range: f64,
    /// Step correction `step / reference_step`: alpha = 1 - (1 - a)^exponent.
    pub opacity_exponent: f64,
    /// Weight sum at which the edge fade reaches full opacity (0: hard edge).
    pub edge_weight: f64,
    /// Early termination: the opacity at which a ray is made opaque
    /// ([`Shading::approach_opaque`]).
    pub ert_alpha: f64,
}

/// Hermite smoothstep on [0, 1], as GLSL's `smoothstep(0, 1, x)`.
fn smoothstep01(x: f64) -> f64 {
    let t = x.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Shading<'_> {
    /// Linear RGBA of the table at `value`, interpolated between entries and
    /// clamped to the domain (opacity still per reference step).
    pub fn lookup(&self, value: f64) -> [f64; 4] {
        let n = self.table.len();
        let u = ((value - self.domain_lo) * self.inv_range).clamp(0.0, 1.0) * (n - 1) as f64;
        let i = (u as usize).min(n - 2);
        let f = u - i as f64;
        let (a, b) = (self.table[i], self.table[i + 1]);
        [0, 1, 2, 3].map(|k| a[k] as f64 + (b[k] as f64 - a[k] as f64) * f)
    }

    /// Opacity factor of the free surface: 0 where no weight, 1 from `edge_weight` on.
    pub fn edge_fade(&self, weight_sum: f64) -> f64 {
        if self.edge_weight > 0.0 {
            smoothstep01(weight_sum / self.edge_weight)
        } else {
            1.0
        }
    }

    /// MIP's accumulation (the twin of `composite_spaced` with
    /// `limits.z` 1): the largest covered value in `acc[0]`, 1 in `acc[1]`.
    pub fn keep_maximum(value: f64, acc: &mut [f64; 4]) {
        acc[0] = if acc[1] > 0.0 {
            acc[0].max(value)
        } else {
            value
        };
        acc[1] = 1.0;
    }

    /// A MIP pixel's colour from its accumulator: the table's colour at the
    /// maximum, opaque; transparent where no sample was covered.
    pub fn mip_colour(&self, acc: [f32; 4]) -> [f32; 4] {
        if acc[1] > 0.0 {
            let c = self.lookup(acc[0] as f64);
            [c[0] as f32, c[1] as f32, c[2] as f32, 1.0]
        } else {
            [0.0; 4]
        }
    }

    /// Front-to-back "over" of one sample into `acc` (premultiplied).
    pub fn composite(&self, value: f64, weight_sum: f64, acc: &mut [f64; 4]) {
        let c = self.lookup(value);
        let alpha = (1.0 - (1.0 - c[3]).powf(self.opacity_exponent)) * self.edge_fade(weight_sum);
        let w = (1.0 - acc[3]) * alpha;
        acc[0] += w * c[0];
        acc[1] += w * c[1];
        acc[2] += w * c[2];
        acc[3] = self.approach_opaque(acc[3] + w);
    }

    /// Early ray termination without a jump (twin of `approach_opaque` in
    /// `glsl/shared/ray.glsl`): past s = 2 ert - 1 the opacity climbs twice as
    /// fast and is exactly 1 once it would pass ert, so stopping there
    /// ([`ray_opaque`]) leaves out nothing. A plain threshold makes the image
    /// jump by a whole sample wherever rounding puts the opacity on either
    /// side of it.
    pub fn approach_opaque(&self, a: f64) -> f64 {
        a.max(2.0 * a - (2.0 * self.ert_alpha - 1.0)).min(1.0)
    }
}

/// Whether a ray's accumulated opacity is whole, so nothing behind counts.
pub fn ray_opaque(acc: &[f64; 4]) -> bool {
    acc[3] >= 1.0
}

/// Isosurface shading (CPU twin of `composite_surface` in `glsl/shared/ray.glsl`):
/// a headlight, so only the share of the gradient along the view matters.
pub const ISO_AMBIENT: f64 = 0.3;
/// Isosurface specular weight, added to every colour channel at full view alignment.
pub const ISO_SPECULAR: f64 = 0.25;
/// Phong exponent of the isosurface highlight, applied to the view alignment.
pub const ISO_SHININESS: i32 = 32;

/// |g_view| / |g| of an eye-space gradient (1 where the gradient vanishes).
pub fn view_alignment(g: [f64; 3]) -> f64 {
    let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    if n > 0.0 {
        (g[2].abs() / n).min(1.0)
    } else {
        1.0
    }
}

impl Shading<'_> {
    /// Front-to-back "over" of an isosurface crossing with colour tf(iso).
    pub fn composite_surface(&self, iso: f64, alignment: f64, opacity: f64, acc: &mut [f64; 4]) {
        let c = self.lookup(iso);
        let light = ISO_AMBIENT + (1.0 - ISO_AMBIENT) * alignment;
        let spec = ISO_SPECULAR * alignment.powi(ISO_SHININESS);
        let w = (1.0 - acc[3]) * opacity;
        for k in 0..3 {
            acc[k] += w * (c[k] * light + spec);
        }
        acc[3] = self.approach_opaque(acc[3] + w);
    }
}

/// Whether the field crosses `iso` between two covered samples.
pub fn crosses(prev: f64, value: f64, iso: f64) -> bool {
    (prev < iso) != (value < iso)
}
