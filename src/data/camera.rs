//! The camera: perspective (a pinhole) or orthographic. GLSL twin:
//! `camera_ray` and `camera_origin` in `glsl/shared/ray.glsl`.

use glam::DVec3;

/// A camera in world units, as the settings and scene files give it: a
/// pinhole, or with `ortho` parallel rays.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    /// Eye position in world space.
    pub position: [f64; 3],
    /// The point the camera looks at; must differ from `position`.
    pub target: [f64; 3],
    /// Approximate up vector; re-orthogonalised by [`Camera::basis`], must not be
    /// parallel to the view direction.
    pub up: [f64; 3],
    /// Vertical field of view in degrees. An orthographic camera frames the
    /// plane through the target as this perspective one would: its image is
    /// `2 |target - position| tan(fov / 2)` high.
    pub fov_y_deg: f64,
    /// Orthographic (`--ortho`): every ray runs along the view direction,
    /// from its own point of the plane through `position` normal to it.
    #[serde(default)]
    pub ortho: bool,
}

/// Changes a user asks of a view (`--eye`, `--target`, `--up`, `--fov`,
/// `--azimuth`, `--elevation`): each replaces one part of it; the orbit
/// angles turn the eye about the (new) target at its distance.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraChange {
    /// The eye.
    pub eye: Option<[f64; 3]>,
    /// The point looked at.
    pub target: Option<[f64; 3]>,
    /// The up vector.
    pub up: Option<[f64; 3]>,
    /// Vertical field of view, degrees.
    pub fov_y_deg: Option<f64>,
    /// Degrees about up ([`Camera::orbit`]); the other angle kept when only one is given.
    pub azimuth_deg: Option<f64>,
    /// Degrees above the plane normal to up.
    pub elevation_deg: Option<f64>,
    /// Orthographic rays (`--ortho`); `None` keeps the camera's own.
    pub ortho: Option<bool>,
}

impl CameraChange {
    /// `camera` with the changes; an error for a degenerate result.
    pub fn apply(&self, camera: Camera) -> crate::Result<Camera> {
        let mut c = camera;
        if let Some(e) = self.eye {
            c.position = e;
        }
        if let Some(t) = self.target {
            c.target = t;
        }
        if let Some(u) = self.up {
            c.up = u;
        }
        if let Some(f) = self.fov_y_deg {
            c.fov_y_deg = f;
        }
        if let Some(o) = self.ortho {
            c.ortho = o;
        }
        if self.azimuth_deg.is_some() || self.elevation_deg.is_some() {
            let (az, el) = c.angles();
            c = c.orbit(
                self.azimuth_deg.unwrap_or(az),
                self.elevation_deg.unwrap_or(el),
            )?;
        }
        c.basis()?;
        Ok(c)
    }
}

/// Orthonormal view basis derived from a [`Camera`].
#[derive(Clone, Copy, Debug)]
pub struct CameraBasis {
    /// Eye position in world space: the origin of every perspective ray, the
    /// centre of an orthographic image.
    pub eye: DVec3,
    /// Unit view direction, from the eye towards the target.
    pub forward: DVec3,
    /// Unit screen-right vector: `forward` crossed with the camera's `up`.
    pub right: DVec3,
    /// Unit screen-up vector, orthogonal to `forward` and `right`.
    pub up: DVec3,
    /// `tan(fov_y / 2)`: the half height of the image plane at unit distance.
    pub tan_half_fov: f64,
    /// An orthographic camera's half image height in world units; `None`
    /// for a perspective one.
    pub ortho_half_height: Option<f64>,
}

impl Camera {
    /// A three-quarter view of the box `lo`..`hi`, the default camera for
    /// files and random sets (`ParticleSet::three_quarter_view` frames a set's
    /// supports).
    pub fn three_quarter_view_of(lo: [f64; 3], hi: [f64; 3]) -> Camera {
        let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let r = (0..3)
            .map(|a| (hi[a] - lo[a]).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-6)
            * 0.5;
        let dir = DVec3::new(1.0, 0.55, 1.25).normalize() * (r / (20f64.to_radians()).sin() * 1.05);
        Camera {
            position: [c[0] + dir.x, c[1] + dir.y, c[2] + dir.z],
            target: c,
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        }
    }

    /// The same view from `factor` times as far away (target, direction and fov kept):
    /// how a far camera is modelled, where the slabs' footprint outgrows the leaves and LOD engages.
    pub fn moved_away(&self, factor: f64) -> crate::Result<Camera> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(crate::Error::Invalid(format!(
                "camera distance factor {factor}: give a finite number > 0"
            )));
        }
        let target = DVec3::from(self.target);
        let eye = target + (DVec3::from(self.position) - target) * factor;
        Ok(Camera {
            position: eye.to_array(),
            ..*self
        })
    }

    /// The camera's direction from its target as (azimuth, elevation) in
    /// degrees, in the frame [`Camera::orbit`] uses.
    pub fn angles(&self) -> (f64, f64) {
        let (u, r0, r1) = self.orbit_frame();
        let d = (DVec3::from(self.position) - DVec3::from(self.target)).normalize_or_zero();
        let el = d.dot(u).clamp(-1.0, 1.0).asin().to_degrees();
        let az = d.dot(r1).atan2(d.dot(r0)).to_degrees();
        (az, el)
    }

    /// The same target, distance, up and fov, seen from `azimuth` degrees
    /// around the up axis (0: from the side of +z, or of +x where up is z;
    /// 90: a quarter turn, right-handed about up) and `elevation` degrees
    /// above the plane normal to up (SPLASH's and ParaView's orbit angles).
    pub fn orbit(&self, azimuth_deg: f64, elevation_deg: f64) -> crate::Result<Camera> {
        if !(azimuth_deg.is_finite() && elevation_deg.is_finite() && elevation_deg.abs() < 90.0) {
            return Err(crate::Error::Invalid(format!(
                "--azimuth {azimuth_deg} --elevation {elevation_deg}: the elevation must lie within (-90, 90) degrees"
            )));
        }
        let (u, r0, r1) = self.orbit_frame();
        let target = DVec3::from(self.target);
        let dist = (DVec3::from(self.position) - target).length();
        let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        let d = el.cos() * (az.cos() * r0 + az.sin() * r1) + el.sin() * u;
        Ok(Camera {
            position: (target + d * dist).to_array(),
            ..*self
        })
    }

    /// Up, and the two directions of azimuth 0 and 90 degrees.
    fn orbit_frame(&self) -> (DVec3, DVec3, DVec3) {
        let u = DVec3::from(self.up).normalize_or(DVec3::Y);
        // Azimuth 0 lies along +z (or +x where up is along z).
        let seed = if u.z.abs() > 0.9 { DVec3::X } else { DVec3::Z };
        let r0 = (seed - u * seed.dot(u)).normalize();
        let r1 = u.cross(r0);
        (u, r0, r1)
    }

    /// The orthonormal view basis; an error if position equals target, up is parallel
    /// to the view direction, or the fov is outside (0, 180) degrees.
    pub fn basis(&self) -> crate::Result<CameraBasis> {
        let eye = DVec3::from(self.position);
        let forward = (DVec3::from(self.target) - eye).normalize_or_zero();
        let right = forward.cross(DVec3::from(self.up)).normalize_or_zero();
        if forward == DVec3::ZERO
            || right == DVec3::ZERO
            || !(self.fov_y_deg > 0.0 && self.fov_y_deg < 180.0)
        {
            return Err(crate::Error::Invalid(
                "camera: position and target must differ, up must not be parallel to the view direction, and the fov must lie in (0, 180) degrees".into(),
            ));
        }
        let up = right.cross(forward);
        let tan_half_fov = (self.fov_y_deg.to_radians() * 0.5).tan();
        let distance = (DVec3::from(self.target) - eye).length();
        Ok(CameraBasis {
            eye,
            forward,
            right,
            up,
            tan_half_fov,
            ortho_half_height: self.ortho.then_some(distance * tan_half_fov),
        })
    }
}

impl CameraBasis {
    /// The image plane's half height: at unit distance (perspective) or in
    /// world units (orthographic).
    fn half_height(&self) -> f64 {
        self.ortho_half_height.unwrap_or(self.tan_half_fov)
    }

    /// Pixel (x, y)'s centre as offsets along right and up on the image
    /// plane (at unit distance, or in world units where orthographic).
    fn screen(&self, x: u32, y: u32, width: u32, height: u32) -> (f64, f64) {
        let aspect = width as f64 / height as f64;
        let sx = (2.0 * (x as f64 + 0.5) / width as f64 - 1.0) * self.half_height() * aspect;
        let sy = (1.0 - 2.0 * (y as f64 + 0.5) / height as f64) * self.half_height();
        (sx, sy)
    }

    /// Unit direction of the ray through the centre of pixel (x, y).
    pub fn ray(&self, x: u32, y: u32, width: u32, height: u32) -> DVec3 {
        if self.ortho_half_height.is_some() {
            return self.forward;
        }
        let (sx, sy) = self.screen(x, y, width, height);
        (self.forward + sx * self.right + sy * self.up).normalize()
    }

    /// Where the ray through the centre of pixel (x, y) starts (t = 0).
    pub fn origin(&self, x: u32, y: u32, width: u32, height: u32) -> DVec3 {
        if self.ortho_half_height.is_none() {
            return self.eye;
        }
        let (sx, sy) = self.screen(x, y, width, height);
        self.eye + sx * self.right + sy * self.up
    }

    /// The point at distance t along pixel (x, y)'s ray.
    pub fn point(&self, x: u32, y: u32, width: u32, height: u32, t: f64) -> DVec3 {
        self.origin(x, y, width, height) + t * self.ray(x, y, width, height)
    }

    /// Where `x` projects, in continuous pixel coordinates (the pixel (i, j)
    /// whose centre's ray passes through it is (i, j) itself), and its depth
    /// along the view direction; `None` behind the eye (perspective).
    pub fn project(&self, x: DVec3, width: u32, height: u32) -> Option<([f64; 2], f64)> {
        let d = x - self.eye;
        let depth = d.dot(self.forward);
        let scale = match self.ortho_half_height {
            Some(_) => 1.0,
            None if depth > 1e-6 * d.length() => 1.0 / depth,
            None => return None,
        };
        let (w, h) = (width as f64, height as f64);
        let hh = self.half_height();
        let sx = d.dot(self.right) * scale / (hh * w / h);
        let sy = d.dot(self.up) * scale / hh;
        Some((
            [(sx + 1.0) * 0.5 * w - 0.5, (1.0 - sy) * 0.5 * h - 0.5],
            depth,
        ))
    }

    /// How far apart neighbouring pixels' rays lie at distance t along them
    /// (a pixel's footprint), for an image `height` pixels high.
    pub fn pixel_footprint(&self, t: f64, height: u32) -> f64 {
        match self.ortho_half_height {
            Some(hh) => 2.0 * hh / height as f64,
            None => 2.0 * self.tan_half_fov * t / height as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orbit_angles_round_trip_and_keep_target_and_distance() {
        let c = Camera {
            position: [1.0, 2.0, 5.0],
            target: [1.0, 0.0, 1.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        };
        let o = c.orbit(90.0, 0.0).unwrap();
        // Up y: azimuth 90 stands on the +x side of the target, level with it.
        let d = DVec3::from(o.position) - DVec3::from(o.target);
        assert!((d.normalize() - DVec3::X).length() < 1e-12, "{d}");
        let dist = (DVec3::from(c.position) - DVec3::from(c.target)).length();
        assert!((d.length() - dist).abs() < 1e-12);
        for (az, el) in [(0.0, 0.0), (37.0, 20.0), (-120.0, -45.0), (179.0, 80.0)] {
            let (a, e) = c.orbit(az, el).unwrap().angles();
            assert!(
                (a - az).abs() < 1e-9 && (e - el).abs() < 1e-9,
                "{az},{el} -> {a},{e}"
            );
        }
        // Up z: azimuth 0 is the +x side.
        let z = Camera {
            up: [0.0, 0.0, 1.0],
            ..c
        }
        .orbit(0.0, 0.0)
        .unwrap();
        let d = DVec3::from(z.position) - DVec3::from(z.target);
        assert!((d.normalize() - DVec3::X).length() < 1e-12, "{d}");
        assert!(c.orbit(0.0, 90.0).is_err());
    }

    #[test]
    fn orthographic_rays_are_parallel_and_frame_the_target_plane() {
        let c = Camera {
            position: [0.0, 0.0, 4.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        };
        let persp = c.basis().unwrap();
        let ortho = Camera { ortho: true, ..c }.basis().unwrap();
        let (w, h) = (64, 48);
        for (x, y) in [(0, 0), (63, 0), (17, 30), (63, 47)] {
            assert_eq!(ortho.ray(x, y, w, h), ortho.forward);
            // On the target plane (t = 4) both views put pixel (x, y) at the same point.
            let a = persp.point(x, y, w, h, 4.0 / persp.ray(x, y, w, h).dot(persp.forward));
            let b = ortho.point(x, y, w, h, 4.0);
            assert!((a - b).length() < 1e-12, "{a} {b}");
            for basis in [persp, ortho] {
                let (px, _) = basis.project(basis.point(x, y, w, h, 2.5), w, h).unwrap();
                assert!((px[0] - x as f64).abs() < 1e-9 && (px[1] - y as f64).abs() < 1e-9);
            }
        }
        let f = ortho.pixel_footprint(1.0, h);
        assert!((f - ortho.pixel_footprint(100.0, h)).abs() < 1e-15);
        assert!((f - persp.pixel_footprint(4.0, h)).abs() < 1e-12);
        assert!(persp.project(DVec3::new(0.0, 0.0, 5.0), w, h).is_none());
        assert!(ortho.project(DVec3::new(0.0, 0.0, 5.0), w, h).is_some());
    }
}
