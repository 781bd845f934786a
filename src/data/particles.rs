//! Particle data: positions, per-particle support radius h, named scalar
//! fields, optional mass and density; the CSV and binary formats.
//!
//! CSV: a header row; columns `x,y,z,h` required, in any order; every other
//! column is a named scalar field (`mass` and `density` are recognised by name
//! and enable the SPH interpolant). Values are decimal numbers; `#` lines are
//! comments.
//!
//! Binary (`.tpc`), little-endian: `b"TPCS"`, `u32` version (1), `u64` count N,
//! `u32` field count F, then F times (`u16` name length, UTF-8 name), then the
//! columns as `f32`: `x[N]`, `y[N]`, `z[N]`, `h[N]`, then each `field[N]` in order.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// A set of SPH particles as columns: one entry per particle in every column.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParticleSet {
    /// World-space position x, y, z of each particle.
    pub positions: Vec<[f32; 3]>,
    /// Support radius h of each particle: its kernel is zero beyond h.
    pub support: Vec<f32>,
    /// Named scalar fields, one value per particle (mass and density among them when present).
    pub fields: Vec<(String, Vec<f32>)>,
}

const REQUIRED: [&str; 4] = ["x", "y", "z", "h"];
const MAGIC: &[u8; 4] = b"TPCS";
const VERSION: u32 = 1;

impl ParticleSet {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the set holds no particles.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The values of the scalar field called `name`, if the set has one.
    pub fn field(&self, name: &str) -> Option<&[f32]> {
        self.fields
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    /// The names of the scalar fields, in column order.
    pub fn field_names(&self) -> Vec<&str> {
        self.fields.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// The `mass` field, if present (needed with density for the SPH interpolant).
    pub fn mass(&self) -> Option<&[f32]> {
        self.field("mass")
    }

    /// The `density` field, if present (needed with mass for the SPH interpolant).
    pub fn density(&self) -> Option<&[f32]> {
        self.field("density")
    }

    /// Per-particle volume m / rho for the SPH interpolant, if both exist.
    pub fn volumes(&self) -> Option<Vec<f32>> {
        let (m, rho) = (self.mass()?, self.density()?);
        Some(m.iter().zip(rho).map(|(m, r)| m / r).collect())
    }

    /// The field to render: `name`, or the first field when `None`.
    pub fn select_field(&self, name: Option<&str>) -> Result<(&str, &[f32])> {
        match name {
            Some(n) => self
                .fields
                .iter()
                .find(|(f, _)| f == n)
                .map(|(f, v)| (f.as_str(), v.as_slice()))
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "no field '{n}'; the particles have: {}",
                        self.field_names().join(", ")
                    ))
                }),
            None => self
                .fields
                .first()
                .map(|(f, v)| (f.as_str(), v.as_slice()))
                .ok_or_else(|| {
                    Error::Invalid("the particles carry no scalar field to render".into())
                }),
        }
    }

    /// Checks every value: finite positions and fields, 0 < h < inf, equal
    /// column lengths. Names the first bad record.
    pub fn validate(&self) -> Result<()> {
        let n = self.positions.len();
        if self.support.len() != n {
            return Err(Error::Invalid(format!(
                "{} positions but {} support radii",
                n,
                self.support.len()
            )));
        }
        for (name, v) in &self.fields {
            if v.len() != n {
                return Err(Error::Invalid(format!(
                    "field '{name}' has {} values for {n} particles",
                    v.len()
                )));
            }
        }
        for (i, (p, h)) in self.positions.iter().zip(&self.support).enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(Error::Invalid(format!(
                    "particle {i}: position {p:?} is not finite; remove or fix that record"
                )));
            }
            if !(h.is_finite() && *h > 0.0) {
                return Err(Error::Invalid(format!(
                    "particle {i}: support radius h = {h} must be positive and finite; give it a radius or drop the particle"
                )));
            }
        }
        for (name, v) in &self.fields {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::Invalid(format!(
                    "particle {i}: field '{name}' = {} is not finite",
                    v[i]
                )));
            }
        }
        Ok(())
    }

    /// The box of all supports (each position +- its support radius); an empty
    /// set gives the inverted box (+inf, -inf).
    pub fn support_bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for (x, h) in self.positions.iter().zip(&self.support) {
            for a in 0..3 {
                lo[a] = lo[a].min(x[a] - h);
                hi[a] = hi[a].max(x[a] + h);
            }
        }
        (lo, hi)
    }

    /// The set in a periodic box `[x0, x1, y0, y1, z0, z1]`: every particle
    /// wrapped into the box, plus an image across each face, edge and corner
    /// whose support reaches into the box, on the axes `periodic` names
    /// (a projection leaves its line of sight out: its column already
    /// integrates a whole period). Inside the box the field is then that of
    /// the minimum image. Supports must be under half the box's edge.
    pub fn with_periodic_images(&self, bounds: [f64; 6], periodic: [bool; 3]) -> Result<Self> {
        let lo = [bounds[0], bounds[2], bounds[4]];
        let len = [
            bounds[1] - bounds[0],
            bounds[3] - bounds[2],
            bounds[5] - bounds[4],
        ];
        if len.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(Error::Invalid(format!(
                "--box {bounds:?}: each max must exceed its min"
            )));
        }
        let largest = self.support.iter().fold(0f32, |m, h| m.max(*h)) as f64;
        for a in 0..3 {
            if periodic[a] && 2.0 * largest >= len[a] {
                return Err(Error::Invalid(format!(
                    "a support of {largest} is half the periodic box's edge {} or more: the minimum image is not unique",
                    len[a]
                )));
            }
        }
        let mut out = ParticleSet {
            positions: Vec::with_capacity(self.len()),
            support: Vec::with_capacity(self.len()),
            fields: self
                .fields
                .iter()
                .map(|(n, _)| (n.clone(), Vec::new()))
                .collect(),
        };
        for (i, p) in self.positions.iter().enumerate() {
            let h = self.support[i] as f64;
            let mut home = [0f64; 3];
            for a in 0..3 {
                home[a] = p[a] as f64;
                if periodic[a] {
                    home[a] = lo[a] + (home[a] - lo[a]).rem_euclid(len[a]);
                }
            }
            // Per axis, the shifts whose image's support meets the box.
            let shifts = |a: usize| -> Vec<f64> {
                let mut v = vec![0.0];
                if periodic[a] {
                    if home[a] - lo[a] < h {
                        v.push(len[a]);
                    }
                    if lo[a] + len[a] - home[a] < h {
                        v.push(-len[a]);
                    }
                }
                v
            };
            let (sx, sy, sz) = (shifts(0), shifts(1), shifts(2));
            for dz in &sz {
                for dy in &sy {
                    for dx in &sx {
                        out.positions.push([
                            (home[0] + dx) as f32,
                            (home[1] + dy) as f32,
                            (home[2] + dz) as f32,
                        ]);
                        out.support.push(self.support[i]);
                        for (k, (_, f)) in self.fields.iter().enumerate() {
                            out.fields[k].1.push(f[i]);
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// Mean support radius (0 for an empty set).
    pub fn mean_support(&self) -> f64 {
        if self.support.is_empty() {
            return 0.0;
        }
        self.support.iter().map(|h| *h as f64).sum::<f64>() / self.support.len() as f64
    }

    /// Smallest and largest value of a field.
    pub fn field_range(values: &[f32]) -> [f32; 2] {
        let lo = values.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if lo.is_finite() && hi > lo {
            [lo, hi]
        } else if lo.is_finite() {
            [lo - 0.5, lo + 0.5]
        } else {
            [0.0, 1.0]
        }
    }

    /// The default camera of files and random sets: a three-quarter view of
    /// the particles' bounds, supports included (of -1..1 when empty).
    pub fn three_quarter_view(&self) -> crate::data::camera::Camera {
        let (lo, hi) = if self.is_empty() {
            ([-1.0; 3], [1.0; 3])
        } else {
            let (lo, hi) = self.support_bounds();
            (lo.map(f64::from), hi.map(f64::from))
        };
        crate::data::camera::Camera::three_quarter_view_of(lo, hi)
    }

    /// The sub-pixel rule (`--min-support-pixels P`): a copy whose every
    /// support radius is at least `pixels` times the pixel footprint (the
    /// distance between neighbouring rays) at the particle's depth in the
    /// view of `camera` on an image `image_height` pixels high, so that no particle falls between the rays of a far
    /// camera. P = 1 is SPLASH's rule (its smoothing length, half our
    /// support, at least half a pixel). Particles behind the eye are kept as
    /// they are. The field changes where a support grows: it is the view's
    /// field, and every method (the reference too) renders the same copy.
    pub fn with_min_support_pixels(
        &self,
        camera: &crate::data::camera::Camera,
        image_height: u32,
        pixels: f64,
    ) -> Result<ParticleSet> {
        if !(pixels.is_finite() && pixels >= 0.0) {
            return Err(Error::Invalid(format!(
                "--min-support-pixels {pixels}: give 0 (off) or a positive number of pixels"
            )));
        }
        let b = camera.basis()?;
        let mut out = self.clone();
        for (p, h) in out.positions.iter().zip(out.support.iter_mut()) {
            let d = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - b.eye;
            let depth = d.dot(b.forward);
            if depth > 0.0 {
                *h = h.max((b.pixel_footprint(depth, image_height) * pixels) as f32);
            }
        }
        Ok(out)
    }

    /// Parses the CSV format of the module docs; `path` names the file in errors,
    /// which give line and column. Values are not checked: call `validate` after.
    pub fn from_csv(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(bytes);
        let parse_err = |line: usize, column: usize, message: String| Error::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message,
        };
        let headers = reader
            .headers()
            .map_err(|e| parse_err(1, 1, format!("cannot read the header row: {e}")))?
            .clone();
        let names: Vec<String> = headers.iter().map(|s| s.to_string()).collect();
        let mut column_of = [usize::MAX; 4];
        for (k, req) in REQUIRED.iter().enumerate() {
            match names.iter().position(|n| n == req) {
                Some(c) => column_of[k] = c,
                None => {
                    return Err(parse_err(
                        1,
                        1,
                        format!(
                            "the header row lacks column '{req}' (required: x,y,z,h; found: {})",
                            names.join(",")
                        ),
                    ))
                }
            }
        }
        for (c, n) in names.iter().enumerate() {
            if n.is_empty() {
                return Err(parse_err(
                    1,
                    c + 1,
                    "empty column name in the header row".into(),
                ));
            }
            if names[..c].contains(n) {
                return Err(parse_err(1, c + 1, format!("column '{n}' appears twice")));
            }
        }
        let field_cols: Vec<usize> = (0..names.len())
            .filter(|c| !column_of.contains(c))
            .collect();
        let mut set = ParticleSet {
            fields: field_cols
                .iter()
                .map(|c| (names[*c].clone(), Vec::new()))
                .collect(),
            ..Default::default()
        };
        for record in reader.records() {
            let record = record.map_err(|e| {
                let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
                parse_err(line, 1, format!("malformed CSV: {e}"))
            })?;
            let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
            if record.len() != names.len() {
                return Err(parse_err(
                    line,
                    record.len().min(names.len()) + 1,
                    format!(
                        "expected {} columns as in the header, found {}",
                        names.len(),
                        record.len()
                    ),
                ));
            }
            let num = |c: usize| -> Result<f32> {
                let text = &record[c];
                text.parse::<f32>().map_err(|_| {
                    parse_err(
                        line,
                        c + 1,
                        format!("column '{}': '{text}' is not a number", names[c]),
                    )
                })
            };
            set.positions
                .push([num(column_of[0])?, num(column_of[1])?, num(column_of[2])?]);
            set.support.push(num(column_of[3])?);
            for (k, c) in field_cols.iter().enumerate() {
                let v = num(*c)?;
                set.fields[k].1.push(v);
            }
        }
        Ok(set)
    }

    /// Writes the CSV format: header `x,y,z,h` then the fields in order, one row per
    /// particle (the inverse of `from_csv`).
    pub fn to_csv(&self) -> String {
        let mut out = String::from("x,y,z,h");
        for (n, _) in &self.fields {
            out.push(',');
            out.push_str(n);
        }
        out.push('\n');
        for i in 0..self.len() {
            let p = self.positions[i];
            out.push_str(&format!("{},{},{},{}", p[0], p[1], p[2], self.support[i]));
            for (_, v) in &self.fields {
                out.push_str(&format!(",{}", v[i]));
            }
            out.push('\n');
        }
        out
    }

    /// Encodes the binary `.tpc` format (version 1) of the module docs.
    pub fn to_binary(&self) -> Vec<u8> {
        let n = self.len();
        let mut out = Vec::with_capacity(24 + n * 4 * (4 + self.fields.len()));
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(n as u64).to_le_bytes());
        out.extend_from_slice(&(self.fields.len() as u32).to_le_bytes());
        for (name, _) in &self.fields {
            out.extend_from_slice(&(name.len() as u16).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
        }
        for axis in 0..3 {
            for p in &self.positions {
                out.extend_from_slice(&p[axis].to_le_bytes());
            }
        }
        for h in &self.support {
            out.extend_from_slice(&h.to_le_bytes());
        }
        for (_, v) in &self.fields {
            for x in v {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out
    }

    /// Decodes the binary `.tpc` format; errors give the byte offset of a bad magic,
    /// version, field name or a length mismatch. Values are not checked: call `validate`.
    pub fn from_binary(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut r = ByteReader {
            bytes,
            offset: 0,
            path: path.to_path_buf(),
        };
        let magic = r.take(4, "the magic bytes TPCS")?;
        if magic != MAGIC {
            return Err(r.error(0, "not a topocast binary file (magic TPCS missing)".into()));
        }
        let version = r.u32("the version")?;
        if version != VERSION {
            return Err(r.error(
                4,
                format!("version {version} is not supported (this build reads version {VERSION})"),
            ));
        }
        let n = r.u64("the particle count")?;
        let field_count = r.u32("the field count")? as usize;
        if field_count > 4096 {
            return Err(r.error(
                16,
                format!("{field_count} fields is implausible; the file is corrupt"),
            ));
        }
        let mut names = Vec::with_capacity(field_count);
        for k in 0..field_count {
            let len = r.u16(&format!("the length of field name {k}"))? as usize;
            let at = r.offset;
            let name = std::str::from_utf8(r.take(len, &format!("field name {k}"))?)
                .map_err(|_| r.error(at as u64, format!("field name {k} is not UTF-8")))?
                .to_string();
            if REQUIRED.contains(&name.as_str()) || names.contains(&name) || name.is_empty() {
                return Err(r.error(
                    at as u64,
                    format!("field name '{name}' is empty, repeated or reserved"),
                ));
            }
            names.push(name);
        }
        let columns = 4u64 + field_count as u64;
        let expected = (r.offset as u64).checked_add(n.saturating_mul(4 * columns));
        match expected {
            Some(e) if e == bytes.len() as u64 => {}
            Some(e) if e > bytes.len() as u64 => {
                return Err(r.error(
                    bytes.len() as u64,
                    format!("truncated: {n} particles with {columns} columns need {e} bytes, the file has {}", bytes.len()),
                ))
            }
            Some(e) => return Err(r.error(e, format!("{} trailing bytes after the last column", bytes.len() as u64 - e))),
            None => return Err(r.error(8, format!("particle count {n} is implausible; the file is corrupt"))),
        }
        let n = n as usize;
        let mut column = |what: &str| -> Result<Vec<f32>> {
            let raw = r.take(n * 4, what)?;
            Ok(raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        };
        let x = column("column x")?;
        let y = column("column y")?;
        let z = column("column z")?;
        let support = column("column h")?;
        let mut fields = Vec::with_capacity(field_count);
        for name in names {
            let v = column(&format!("field {name}"))?;
            fields.push((name, v));
        }
        let positions = (0..n).map(|i| [x[i], y[i], z[i]]).collect();
        Ok(ParticleSet {
            positions,
            support,
            fields,
        })
    }
}

struct ByteReader<'a> {
    bytes: &'a [u8],
    offset: usize,
    path: PathBuf,
}

impl<'a> ByteReader<'a> {
    fn error(&self, offset: u64, message: String) -> Error {
        Error::Binary {
            path: self.path.clone(),
            offset,
            message,
        }
    }

    fn take(&mut self, len: usize, what: &str) -> Result<&'a [u8]> {
        let end = self
            .offset
            .checked_add(len)
            .filter(|e| *e <= self.bytes.len());
        match end {
            Some(end) => {
                let s = &self.bytes[self.offset..end];
                self.offset = end;
                Ok(s)
            }
            None => Err(self.error(
                self.offset as u64,
                format!("truncated: the file ends before {what}"),
            )),
        }
    }

    fn u16(&mut self, what: &str) -> Result<u16> {
        let b = self.take(2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self, what: &str) -> Result<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, what: &str) -> Result<u64> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
}

/// Loads a points file for `topocast sample`: header `x,y,z`.
pub fn load_points(path: &Path) -> Result<Vec<[f32; 3]>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_points(&bytes, path)
}

/// `load_points` on bytes already read (`path` names them in errors).
pub fn parse_points(bytes: &[u8], path: &Path) -> Result<Vec<[f32; 3]>> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(bytes);
    let parse_err = |line: usize, column: usize, message: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        column,
        message,
    };
    let headers = reader
        .headers()
        .map_err(|e| parse_err(1, 1, format!("cannot read the header row: {e}")))?
        .clone();
    let names: Vec<&str> = headers.iter().collect();
    let cols: Vec<usize> = ["x", "y", "z"]
        .iter()
        .map(|c| {
            names.iter().position(|n| n == c).ok_or_else(|| {
                parse_err(
                    1,
                    1,
                    format!("the header row lacks column '{c}' (expected x,y,z)"),
                )
            })
        })
        .collect::<Result<_>>()?;
    let mut points = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            parse_err(
                e.position().map(|p| p.line() as usize).unwrap_or(0),
                1,
                format!("malformed CSV: {e}"),
            )
        })?;
        let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
        if record.len() != names.len() {
            return Err(parse_err(
                line,
                record.len().min(names.len()) + 1,
                format!("expected {} columns, found {}", names.len(), record.len()),
            ));
        }
        let mut p = [0f32; 3];
        for (k, c) in cols.iter().enumerate() {
            let text = &record[*c];
            p[k] = text
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    parse_err(
                        line,
                        c + 1,
                        format!("column '{}': '{text}' is not a finite number", names[*c]),
                    )
                })?;
        }
        points.push(p);
    }
    Ok(points)
}

/// Particles as the GPU stages read them.
pub struct GpuParticles {
    /// Number of particles: the length of every buffer in elements.
    pub count: u32,
    /// xyz position, w support radius h.
    pub pos_h: crate::gpu::Buffer,
    /// The rendered scalar field.
    pub value: crate::gpu::Buffer,
    /// m / rho per particle (ones when the set has no mass and density).
    pub volume: crate::gpu::Buffer,
    /// The weight of the LOD merge: mass, or h^3 (a volume) without mass.
    pub mass: crate::gpu::Buffer,
}

impl GpuParticles {
    /// The particle buffers, with the texel formats the casts read them in
    /// (pos_h as RGBA32F texels, value and volume as R32F).
    pub fn new(
        count: u32,
        pos_h: crate::gpu::Buffer,
        value: crate::gpu::Buffer,
        volume: crate::gpu::Buffer,
        mass: crate::gpu::Buffer,
    ) -> Result<Self> {
        Ok(GpuParticles {
            count,
            pos_h: pos_h.with_texel_format(ash::vk::Format::R32G32B32A32_SFLOAT)?,
            value: value.with_texel_format(ash::vk::Format::R32_SFLOAT)?,
            volume: volume.with_texel_format(ash::vk::Format::R32_SFLOAT)?,
            mass,
        })
    }

    /// Uploads `set` with `field` as the rendered value; volume is ones without
    /// mass and density, and mass is h^3 without mass.
    pub fn upload(ctx: &crate::gpu::Context, set: &ParticleSet, field: &[f32]) -> Result<Self> {
        let pos_h: Vec<[f32; 4]> = set
            .positions
            .iter()
            .zip(&set.support)
            .map(|(p, h)| [p[0], p[1], p[2], *h])
            .collect();
        let volume = set.volumes().unwrap_or_else(|| vec![1.0; set.len()]);
        let mass = set
            .mass()
            .map(|m| m.to_vec())
            .unwrap_or_else(|| set.support.iter().map(|h| h * h * h).collect());
        GpuParticles::new(
            set.len() as u32,
            ctx.upload_buffer("particles pos_h", bytemuck::cast_slice(&pos_h))?,
            ctx.upload_buffer("particles value", bytemuck::cast_slice(field))?,
            ctx.upload_buffer("particles volume", bytemuck::cast_slice(&volume))?,
            ctx.upload_buffer("particles mass", bytemuck::cast_slice(&mass))?,
        )
    }

    /// GPU memory the four buffers take, in bytes.
    pub fn bytes(&self) -> u64 {
        self.pos_h.size() + self.value.size() + self.volume.size() + self.mass.size()
    }
}
