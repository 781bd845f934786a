//! Readers for what users' simulators write (issue 7): legacy VTK (ASCII and
//! BINARY; POLYDATA and UNSTRUCTURED_GRID; POINT_DATA SCALARS, VECTORS,
//! NORMALS and FIELD arrays, as SPlisHSPlasH and DualSPHysics write them) and
//! partio's `.bgeo` (Houdini geometry, gzip-compressed or not, as
//! SPlisHSPlasH writes it) and Phantom's full dumps (Fortran unformatted
//! records with a tagged header; the smoothing length h of its M4 cubic
//! spline gives a support of 2h, the header's `massoftype` and `hfact` give
//! mass and density rho = m (hfact / h)^3). The format is recognised from the first bytes.
//!
//! Every attribute becomes a named scalar field; a 3-component attribute
//! `v` becomes `v.x`, `v.y`, `v.z` and its magnitude `v`, any other
//! multi-component one `v.0`, `v.1`, ... Neither format carries a support
//! radius, so the caller gives one (`--support-radius R`); a missing one is an
//! error. Malformed or truncated input is an error that names the line (VTK
//! text) or the byte offset (binary data) and loads nothing.

use crate::error::{Error, Result};
use crate::ParticleSet;
use std::io::Read;
use std::path::Path;

/// Settings of a load that the file may not carry.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoadOptions {
    /// Support radius h of every particle; replaces any the file carries.
    pub support_radius: Option<f32>,
}

/// What the first bytes say a file is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// topocast's own binary `.tpc` (magic `TPCS`), see `crate::data::particles`.
    TopocastBinary,
    /// Legacy VTK, ASCII or BINARY (header `# vtk DataFile`).
    Vtk,
    /// partio's `.bgeo`, gzip-compressed (gzip magic) or plain (magic `Bgeo`).
    Bgeo,
    /// A Phantom full dump: a first Fortran record of 20 or 24 bytes tagged 60769.
    Phantom,
    /// Anything else: read as topocast's CSV.
    Csv,
}

/// Phantom's first record: int i1 = 60769, real r1, int i2, int iversion, int i3.
const PHANTOM_TAG: i32 = 60769;

const GZIP: [u8; 2] = [0x1f, 0x8b];

/// The format `bytes` hold, from their first bytes only; CSV when nothing else matches.
pub fn detect(bytes: &[u8]) -> Format {
    if bytes.starts_with(b"TPCS") {
        Format::TopocastBinary
    } else if bytes.starts_with(b"# vtk DataFile") {
        Format::Vtk
    } else if bytes.starts_with(&GZIP) || bytes.starts_with(b"Bgeo") {
        Format::Bgeo
    } else if bytes.len() >= 8
        && matches!(
            i32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]),
            20 | 24
        )
        && i32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) == PHANTOM_TAG
    {
        Format::Phantom
    } else {
        Format::Csv
    }
}

/// Positions and named attributes before a support radius is given.
struct Points {
    positions: Vec<[f32; 3]>,
    support: Option<Vec<f32>>,
    fields: Vec<(String, Vec<f32>)>,
}

impl Points {
    /// Adds an attribute of `components` values per point (row-major).
    fn add(&mut self, name: &str, components: usize, values: Vec<f64>) {
        // x, y, z and h are the particle's own columns (CSV, binary).
        let renamed;
        let name = if matches!(name, "x" | "y" | "z" | "h") {
            renamed = format!("{name}_attribute");
            renamed.as_str()
        } else {
            name
        };
        let n = self.positions.len();
        let column =
            |c: usize| -> Vec<f32> { (0..n).map(|i| values[i * components + c] as f32).collect() };
        match components {
            1 => self.fields.push((name.to_string(), column(0))),
            3 => {
                let magnitude = (0..n)
                    .map(|i| {
                        let v = &values[3 * i..3 * i + 3];
                        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() as f32
                    })
                    .collect();
                self.fields.push((name.to_string(), magnitude));
                for (c, axis) in ["x", "y", "z"].iter().enumerate() {
                    self.fields.push((format!("{name}.{axis}"), column(c)));
                }
            }
            _ => {
                for c in 0..components {
                    self.fields.push((format!("{name}.{c}"), column(c)));
                }
            }
        }
    }

    fn into_set(self, path: &Path, options: &LoadOptions) -> Result<ParticleSet> {
        let n = self.positions.len();
        let support = match (options.support_radius, self.support) {
            (Some(r), _) => {
                if !(r.is_finite() && r > 0.0) {
                    return Err(Error::Invalid(format!("--support-radius {r}: give a positive radius")));
                }
                vec![r; n]
            }
            (None, Some(h)) => h,
            (None, None) => {
                return Err(Error::Invalid(format!(
                    "{}: the file carries no per-particle support radius; give one with --support-radius R \
                     (SPlisHSPlasH's kernel support is 4 x its particle radius)",
                    path.display()
                )))
            }
        };
        Ok(ParticleSet {
            positions: self.positions,
            support,
            fields: self.fields,
        })
    }
}

/// Loads a VTK or bgeo file (the caller has checked `detect`).
pub fn load(bytes: &[u8], path: &Path, options: &LoadOptions) -> Result<ParticleSet> {
    load_as(detect(bytes), bytes, path, options)
}

/// Reads `bytes` as a VTK, bgeo or Phantom file, whatever their first bytes say.
pub fn load_as(
    format: Format,
    bytes: &[u8],
    path: &Path,
    options: &LoadOptions,
) -> Result<ParticleSet> {
    let points = match format {
        Format::Vtk => read_vtk(bytes, path)?,
        Format::Bgeo => read_bgeo(bytes, path)?,
        Format::Phantom => read_phantom(bytes, path)?,
        other => {
            return Err(Error::Invalid(format!(
                "{}: not a VTK or bgeo file ({other:?})",
                path.display()
            )))
        }
    };
    points.into_set(path, options)
}

// ---- legacy VTK -----------------------------------------------------------

struct VtkReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    line: usize,
    path: &'a Path,
    binary: bool,
}

impl<'a> VtkReader<'a> {
    fn parse_error(&self, message: String) -> Error {
        Error::Parse {
            path: self.path.to_path_buf(),
            line: self.line,
            column: 0,
            message,
        }
    }

    fn binary_error(&self, offset: usize, message: String) -> Error {
        Error::Binary {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            message,
        }
    }

    /// The rest of the current line (without the newline).
    fn line_text(&mut self) -> Option<&'a str> {
        if self.pos >= self.bytes.len() {
            return None;
        }
        let start = self.pos;
        let end = self.bytes[start..]
            .iter()
            .position(|b| *b == b'\n')
            .map(|k| start + k)
            .unwrap_or(self.bytes.len());
        self.pos = (end + 1).min(self.bytes.len());
        self.line += 1;
        let text = std::str::from_utf8(&self.bytes[start..end]).unwrap_or("");
        Some(text.trim_end_matches('\r'))
    }

    /// The next non-empty line, split into words (None at the end of the file).
    fn keyword_line(&mut self) -> Option<Vec<&'a str>> {
        loop {
            let text = self.line_text()?;
            let words: Vec<&str> = text.split_whitespace().collect();
            if !words.is_empty() {
                return Some(words);
            }
        }
    }

    /// The next whitespace-separated token of ASCII data.
    fn token(&mut self, what: &str) -> Result<&'a str> {
        while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
            if self.bytes[self.pos] == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            return Err(self.parse_error(format!("the file ends before {what}")));
        }
        std::str::from_utf8(&self.bytes[start..self.pos])
            .map_err(|_| self.parse_error(format!("{what} is not text")))
    }

    /// `a * b` values, or an error naming `what` when the header's counts overflow.
    fn product(&self, a: usize, b: usize, what: &str) -> Result<usize> {
        a.checked_mul(b)
            .ok_or_else(|| self.parse_error(format!("{what}: {a} x {b} values overflow")))
    }

    /// `count` values of VTK type `kind` (big-endian in BINARY files).
    fn values(&mut self, kind: &str, count: usize, what: &str) -> Result<Vec<f64>> {
        let kind = kind.to_ascii_lowercase();
        if !self.binary {
            // A count from the header is not trusted for the allocation: every
            // ASCII value takes at least two bytes.
            let mut out = Vec::with_capacity(count.min((self.bytes.len() - self.pos) / 2 + 1));
            for k in 0..count {
                let t = self.token(what)?;
                let v: f64 = t.parse().map_err(|_| Error::Parse {
                    path: self.path.to_path_buf(),
                    // The line holding the token (1-based).
                    line: 1 + self.bytes[..self.pos]
                        .iter()
                        .filter(|b| **b == b'\n')
                        .count(),
                    column: 0,
                    message: format!("{what}: value {k} '{t}' is not a number"),
                })?;
                out.push(v);
            }
            // The data's last line.
            while self.pos < self.bytes.len() && self.bytes[self.pos] != b'\n' {
                self.pos += 1;
            }
            return Ok(out);
        }
        let size = match kind.as_str() {
            "float" => 4,
            "double" => 8,
            "int" | "unsigned_int" | "vtkidtype" => 4,
            "long" | "unsigned_long" | "vtktypeint64" | "vtktypeuint64" => 8,
            "short" | "unsigned_short" => 2,
            "char" | "unsigned_char" | "bit" => 1,
            other => return Err(self.parse_error(format!("{what}: unknown data type '{other}'"))),
        };
        let len = count
            .checked_mul(size)
            .ok_or_else(|| self.parse_error(format!("{what}: {count} values overflow")))?;
        let end = self.pos.checked_add(len).filter(|e| *e <= self.bytes.len());
        let Some(end) = end else {
            return Err(self.binary_error(
                self.pos,
                format!(
                    "truncated: {what} needs {len} bytes, the file has {} left",
                    self.bytes.len() - self.pos
                ),
            ));
        };
        let data = &self.bytes[self.pos..end];
        let out = data
            .chunks_exact(size)
            .map(|b| match (kind.as_str(), size) {
                ("float", _) => f32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ("double", _) => f64::from_be_bytes(b.try_into().unwrap_or([0; 8])),
                ("unsigned_int", _) => u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                (_, 4) => i32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ("unsigned_long" | "vtktypeuint64", _) => {
                    u64::from_be_bytes(b.try_into().unwrap_or([0; 8])) as f64
                }
                (_, 8) => i64::from_be_bytes(b.try_into().unwrap_or([0; 8])) as f64,
                ("unsigned_short", _) => u16::from_be_bytes([b[0], b[1]]) as f64,
                (_, 2) => i16::from_be_bytes([b[0], b[1]]) as f64,
                ("char", _) => b[0] as i8 as f64,
                _ => b[0] as f64,
            })
            .collect();
        self.pos = end;
        // Binary blocks end with a newline before the next keyword.
        if self.pos < self.bytes.len() && self.bytes[self.pos] == b'\n' {
            self.pos += 1;
        }
        Ok(out)
    }

    fn number(&self, word: Option<&&str>, what: &str) -> Result<usize> {
        let w = word.ok_or_else(|| self.parse_error(format!("{what} is missing")))?;
        w.parse::<usize>()
            .map_err(|_| self.parse_error(format!("{what} '{w}' is not a count")))
    }
}

fn read_vtk(bytes: &[u8], path: &Path) -> Result<Points> {
    let mut r = VtkReader {
        bytes,
        pos: 0,
        line: 0,
        path,
        binary: false,
    };
    let _version = r.line_text();
    let _title = r
        .line_text()
        .ok_or_else(|| r.parse_error("the file ends before its title line".into()))?;
    let mode = r
        .keyword_line()
        .ok_or_else(|| r.parse_error("the file ends before ASCII or BINARY".into()))?;
    r.binary = match mode[0].to_ascii_uppercase().as_str() {
        "ASCII" => false,
        "BINARY" => true,
        other => return Err(r.parse_error(format!("expected ASCII or BINARY, found '{other}'"))),
    };
    let dataset = r
        .keyword_line()
        .ok_or_else(|| r.parse_error("the file ends before DATASET".into()))?;
    if dataset.len() < 2 || !dataset[0].eq_ignore_ascii_case("DATASET") {
        return Err(r.parse_error(format!("expected DATASET, found '{}'", dataset.join(" "))));
    }
    let kind = dataset[1].to_ascii_uppercase();
    if kind != "POLYDATA" && kind != "UNSTRUCTURED_GRID" {
        return Err(r.parse_error(format!(
            "DATASET {kind}: topocast reads POLYDATA and UNSTRUCTURED_GRID (particles as points)"
        )));
    }
    let mut points = Points {
        positions: Vec::new(),
        support: None,
        fields: Vec::new(),
    };
    let mut have_points = false;
    // Attribute sections after POINT_DATA belong to the points; after CELL_DATA they are skipped.
    let mut section: Option<(bool, usize)> = None;
    while let Some(words) = r.keyword_line() {
        let key = words[0].to_ascii_uppercase();
        match key.as_str() {
            "POINTS" => {
                if have_points {
                    return Err(r.parse_error("POINTS given twice".into()));
                }
                let n = r.number(words.get(1), "the POINTS count")?;
                let kind = words.get(2).copied().unwrap_or("float");
                let v = r.values(kind, n.saturating_mul(3), "the POINTS data")?;
                points.positions = v
                    .chunks_exact(3)
                    .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                    .collect();
                have_points = true;
            }
            "CELLS" | "VERTICES" | "LINES" | "POLYGONS" | "TRIANGLE_STRIPS" => {
                let size = r.number(words.get(2), &format!("the {key} size"))?;
                r.values("int", size, &format!("the {key} data"))?;
            }
            "OFFSETS" | "CONNECTIVITY" => {
                // VTK 5.1 writes cells as two arrays: OFFSETS vtktypeint64 n+1, CONNECTIVITY ... m.
                return Err(r.parse_error(format!(
                    "{key}: cells in the VTK 5.1 layout are not read yet; write the file as legacy VTK 4.x"
                )));
            }
            "CELL_TYPES" => {
                let n = r.number(words.get(1), "the CELL_TYPES count")?;
                r.values("int", n, "the CELL_TYPES data")?;
            }
            "METADATA" => {
                // Skip to the blank line that ends the block.
                while let Some(t) = r.line_text() {
                    if t.trim().is_empty() {
                        break;
                    }
                }
            }
            "POINT_DATA" | "CELL_DATA" => {
                let n = r.number(words.get(1), &format!("the {key} count"))?;
                let of_points = key == "POINT_DATA";
                if of_points && have_points && n != points.positions.len() {
                    return Err(r.parse_error(format!(
                        "POINT_DATA {n} for {} points",
                        points.positions.len()
                    )));
                }
                section = Some((of_points, n));
            }
            "SCALARS"
            | "VECTORS"
            | "NORMALS"
            | "COLOR_SCALARS"
            | "TEXTURE_COORDINATES"
            | "TENSORS"
            | "FIELD" => {
                let Some((of_points, n)) = section else {
                    return Err(r.parse_error(format!("{key} before POINT_DATA or CELL_DATA")));
                };
                let mut arrays: Vec<(String, usize, Vec<f64>)> = Vec::new();
                match key.as_str() {
                    "SCALARS" => {
                        let name = words
                            .get(1)
                            .ok_or_else(|| r.parse_error("SCALARS without a name".into()))?;
                        let kind = words.get(2).copied().unwrap_or("float");
                        let comps = match words.get(3) {
                            Some(_) => r.number(words.get(3), "the SCALARS component count")?,
                            None => 1,
                        };
                        // LOOKUP_TABLE line (optional in practice).
                        let save = (r.pos, r.line);
                        match r.keyword_line() {
                            Some(w) if w[0].eq_ignore_ascii_case("LOOKUP_TABLE") => {}
                            _ => (r.pos, r.line) = save,
                        }
                        let v = r.values(
                            kind,
                            r.product(n, comps, "SCALARS")?,
                            &format!("SCALARS {name}"),
                        )?;
                        arrays.push((name.to_string(), comps, v));
                    }
                    "VECTORS" | "NORMALS" => {
                        let name = words
                            .get(1)
                            .ok_or_else(|| r.parse_error(format!("{key} without a name")))?;
                        let kind = words.get(2).copied().unwrap_or("float");
                        let v = r.values(kind, r.product(n, 3, &key)?, &format!("{key} {name}"))?;
                        arrays.push((name.to_string(), 3, v));
                    }
                    "TEXTURE_COORDINATES" => {
                        let name = words.get(1).copied().unwrap_or("tcoords");
                        let comps = r.number(words.get(2), "the TEXTURE_COORDINATES dimension")?;
                        let kind = words.get(3).copied().unwrap_or("float");
                        let v =
                            r.values(kind, r.product(n, comps, &key)?, &format!("{key} {name}"))?;
                        arrays.push((name.to_string(), comps, v));
                    }
                    "TENSORS" => {
                        let name = words.get(1).copied().unwrap_or("tensors");
                        let kind = words.get(2).copied().unwrap_or("float");
                        let v = r.values(kind, r.product(n, 9, &key)?, &format!("{key} {name}"))?;
                        arrays.push((name.to_string(), 9, v));
                    }
                    "COLOR_SCALARS" => {
                        let name = words.get(1).copied().unwrap_or("colors");
                        let comps = r.number(words.get(2), "the COLOR_SCALARS component count")?;
                        let kind = if r.binary { "unsigned_char" } else { "float" };
                        let v =
                            r.values(kind, r.product(n, comps, &key)?, &format!("{key} {name}"))?;
                        arrays.push((name.to_string(), comps, v));
                    }
                    _ => {
                        let count = r.number(words.get(2), "the FIELD array count")?;
                        for _ in 0..count {
                            let head = r.keyword_line().ok_or_else(|| {
                                r.parse_error("the file ends inside a FIELD".into())
                            })?;
                            if head.len() < 4 {
                                return Err(r.parse_error(format!(
                                    "FIELD array header '{}': expected name, components, tuples, type",
                                    head.join(" ")
                                )));
                            }
                            let comps =
                                r.number(head.get(1), "the FIELD array's component count")?;
                            let tuples = r.number(head.get(2), "the FIELD array's tuple count")?;
                            if of_points && tuples != n {
                                return Err(r.parse_error(format!(
                                    "FIELD array {} has {tuples} tuples for {n} points",
                                    head[0]
                                )));
                            }
                            let v = r.values(
                                head[3],
                                r.product(comps, tuples, "FIELD array")?,
                                &format!("FIELD array {}", head[0]),
                            )?;
                            arrays.push((head[0].to_string(), comps, v));
                        }
                    }
                }
                if of_points {
                    if !have_points {
                        return Err(r.parse_error("point data before POINTS".into()));
                    }
                    if n != points.positions.len() {
                        return Err(r.parse_error(format!(
                            "POINT_DATA {n} for {} points",
                            points.positions.len()
                        )));
                    }
                    for (name, comps, v) in arrays {
                        points.add(&name, comps, v);
                    }
                }
            }
            other => {
                return Err(r.parse_error(format!("unexpected keyword '{other}'")));
            }
        }
    }
    if !have_points {
        return Err(r.parse_error("no POINTS in the file".into()));
    }
    Ok(points)
}

// ---- partio bgeo ----------------------------------------------------------

struct BeReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
    /// Byte offsets are in the decompressed stream when the file was gzip-compressed.
    compressed: bool,
}

impl<'a> BeReader<'a> {
    fn take(&mut self, len: usize, what: &str) -> Result<&'a [u8]> {
        match self.pos.checked_add(len).filter(|e| *e <= self.bytes.len()) {
            Some(end) => {
                let s = &self.bytes[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(Error::Binary {
                path: self.path.to_path_buf(),
                offset: self.pos as u64,
                message: format!(
                    "truncated: the {}data end before {what}",
                    if self.compressed { "decompressed " } else { "" }
                ),
            }),
        }
    }
    fn u16(&mut self, what: &str) -> Result<u16> {
        let b = self.take(2, what)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn f32(&mut self, what: &str) -> Result<f32> {
        Ok(f32::from_bits(self.u32(what)?))
    }
    fn error(&self, message: String) -> Error {
        Error::Binary {
            path: self.path.to_path_buf(),
            offset: self.pos as u64,
            message,
        }
    }
}

fn read_bgeo(bytes: &[u8], path: &Path) -> Result<Points> {
    let mut inflated = Vec::new();
    let compressed = bytes.starts_with(&GZIP);
    let data: &[u8] = if compressed {
        // A bound on what a small file may inflate to (a gzip bomb): particle
        // data compresses far less than 256:1.
        let limit = (bytes.len() as u64).saturating_mul(256).max(1 << 20);
        let read = flate2::read::GzDecoder::new(bytes)
            .take(limit + 1)
            .read_to_end(&mut inflated)
            .map_err(|e| Error::Binary {
                path: path.to_path_buf(),
                offset: 0,
                message: format!("the gzip stream is damaged: {e}"),
            })?;
        if read as u64 > limit {
            return Err(Error::Binary {
                path: path.to_path_buf(),
                offset: 0,
                message: format!(
                    "the gzip stream inflates past {limit} bytes, 256 times the file: not particle data"
                ),
            });
        }
        &inflated
    } else {
        bytes
    };
    let mut r = BeReader {
        bytes: data,
        pos: 0,
        path,
        compressed,
    };
    let magic = r.take(5, "the magic bytes BgeoV")?;
    if magic != b"BgeoV" {
        return Err(r.error("not a bgeo file (magic BgeoV missing)".into()));
    }
    let version = r.u32("the version")?;
    if version != 5 {
        return Err(r.error(format!(
            "bgeo version {version}: topocast reads version 5 (partio's)"
        )));
    }
    let n = r.u32("the point count")? as usize;
    let _prims = r.u32("the primitive count")?;
    let _point_groups = r.u32("the point group count")?;
    let _prim_groups = r.u32("the primitive group count")?;
    let point_attributes = r.u32("the point attribute count")?;
    let _vertex_attributes = r.u32("the vertex attribute count")?;
    let _prim_attributes = r.u32("the primitive attribute count")?;
    let _detail_attributes = r.u32("the detail attribute count")?;
    if n > 1 << 31 {
        return Err(r.error(format!("{n} points: more than topocast can hold")));
    }
    // Attribute headers: name, size (words), type, defaults (or an index type's strings).
    let mut attrs: Vec<(String, usize, u32)> = Vec::new();
    for a in 0..point_attributes {
        let len = r.u16(&format!("attribute {a}'s name length"))? as usize;
        let name = r.take(len, &format!("attribute {a}'s name"))?;
        let name = String::from_utf8_lossy(name).into_owned();
        let size = r.u16(&format!("attribute {name}'s size"))? as usize;
        let kind = r.u32(&format!("attribute {name}'s type"))?;
        match kind {
            0 | 1 | 5 => {
                r.take(4 * size, &format!("attribute {name}'s defaults"))?;
            }
            4 => {
                let strings = r.u32(&format!("attribute {name}'s string count"))?;
                for _ in 0..strings {
                    let l = r.u16(&format!("a string of attribute {name}"))? as usize;
                    r.take(l, &format!("a string of attribute {name}"))?;
                }
            }
            other => {
                return Err(r.error(format!(
                    "attribute {name}: type {other} is not read (float, int, vector, index are)"
                )))
            }
        }
        attrs.push((name, size, kind));
    }
    // The header's count is checked against the bytes there before anything
    // is allocated for it: x, y, z, w and every attribute's words per point.
    let record_words = 4 + attrs.iter().map(|(_, size, _)| *size).sum::<usize>();
    let needed = n.checked_mul(record_words * 4);
    if needed.map_or(true, |b| b > data.len() - r.pos) {
        return Err(r.error(format!(
            "truncated: {n} points of {} bytes each need more than the {} bytes left",
            record_words * 4,
            data.len() - r.pos
        )));
    }
    let mut positions = Vec::with_capacity(n);
    let mut columns: Vec<Vec<f64>> = attrs
        .iter()
        .map(|(_, size, _)| Vec::with_capacity(n * size))
        .collect();
    for i in 0..n {
        let what = format!("point {i}");
        let (x, y, z) = (r.f32(&what)?, r.f32(&what)?, r.f32(&what)?);
        let _w = r.f32(&what)?;
        positions.push([x, y, z]);
        for ((_, size, kind), col) in attrs.iter().zip(columns.iter_mut()) {
            for _ in 0..*size {
                let bits = r.u32(&what)?;
                col.push(match kind {
                    1 | 4 => bits as i32 as f64,
                    _ => f32::from_bits(bits) as f64,
                });
            }
        }
    }
    let mut points = Points {
        positions,
        support: None,
        fields: Vec::new(),
    };
    for ((name, size, _), col) in attrs.into_iter().zip(columns) {
        points.add(&name, size, col);
    }
    Ok(points)
}

// ---- Phantom full dumps -----------------------------------------------------

/// Fortran unformatted sequential records (little-endian 4-byte markers).
struct Records<'a> {
    bytes: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Records<'a> {
    fn error(&self, offset: usize, message: String) -> Error {
        Error::Binary {
            path: self.path.to_path_buf(),
            offset: offset as u64,
            message,
        }
    }

    fn next(&mut self, what: &str) -> Result<&'a [u8]> {
        let start = self.pos;
        let marker = |at: usize| -> Option<usize> {
            let b = self.bytes.get(at..at + 4)?;
            Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
        };
        let len = marker(start)
            .ok_or_else(|| self.error(start, format!("truncated: the file ends before {what}")))?;
        let end = start + 4 + len;
        let body = self.bytes.get(start + 4..end).ok_or_else(|| {
            self.error(
                start,
                format!(
                    "truncated: {what} needs {len} bytes, the file has {} left",
                    self.bytes.len().saturating_sub(start + 4)
                ),
            )
        })?;
        if marker(end) != Some(len) {
            return Err(self.error(
                end,
                format!("{what}: the record's closing length marker does not match ({len} bytes)"),
            ));
        }
        self.pos = end + 4;
        Ok(body)
    }

    fn i32(&mut self, what: &str) -> Result<i32> {
        let b = self.next(what)?;
        if b.len() < 4 {
            return Err(self.error(
                self.pos,
                format!(
                    "{what}: a {}-byte record where an int was expected",
                    b.len()
                ),
            ));
        }
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

/// Sizes in bytes of Phantom's eight data types in file order:
/// int, int*1, int*2, int*4, int*8, real, real*4, real*8.
fn phantom_sizes(real: usize) -> [usize; 8] {
    [4, 1, 2, 4, 8, real, 4, 8]
}

fn phantom_value(b: &[u8], kind: usize, real: usize) -> f64 {
    match (kind, phantom_sizes(real)[kind]) {
        (1, _) => b[0] as i8 as f64,
        (2, _) => i16::from_le_bytes([b[0], b[1]]) as f64,
        (0 | 3, _) => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        (4, _) => i64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])) as f64,
        (_, 4) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])),
    }
}

fn tags(body: &[u8]) -> Vec<String> {
    body.chunks(16)
        .map(|t| String::from_utf8_lossy(t).trim().to_string())
        .collect()
}

/// A Phantom dump's first records up to the header's end: the header's
/// (tag, value) pairs, the reader there and the size of a real.
fn phantom_header<'a>(
    bytes: &'a [u8],
    path: &'a Path,
) -> Result<(Vec<(String, f64)>, Records<'a>, usize)> {
    let mut r = Records {
        bytes,
        pos: 0,
        path,
    };
    let first = r.next("the first record")?;
    // i1 (int), r1 (real: 4 or 8 bytes), i2, iversion, i3.
    let real = first.len().saturating_sub(16);
    if real != 4 && real != 8 {
        return Err(r.error(
            0,
            format!("first record of {} bytes: not a Phantom dump", first.len()),
        ));
    }
    let ident = r.next("the file identifier")?;
    let ident = String::from_utf8_lossy(ident).trim().to_string();
    if !ident.starts_with('F') {
        return Err(r.error(
            r.pos,
            format!("'{ident}' is not a full dump (small dumps carry no h)"),
        ));
    }
    // The header: per data type, a count, then (if any) the tags and the values.
    let sizes = phantom_sizes(real);
    let mut header: Vec<(String, f64)> = Vec::new();
    for (kind, size) in sizes.iter().enumerate() {
        let n = r.i32("a header count")?;
        if n < 0 {
            return Err(r.error(r.pos, format!("negative header count {n}")));
        }
        if n > 0 {
            let names = tags(r.next("header tags")?);
            let values = r.next("header values")?;
            if values.len() < n as usize * size {
                return Err(r.error(
                    r.pos,
                    format!(
                        "{n} header values need {} bytes, the record has {}",
                        n as usize * size,
                        values.len()
                    ),
                ));
            }
            for (k, name) in names.into_iter().take(n as usize).enumerate() {
                header.push((name, phantom_value(&values[k * size..], kind, real)));
            }
        }
    }
    Ok((header, r, real))
}

/// The periodic box `[xmin, xmax, ymin, ymax, zmin, zmax]` a Phantom dump's
/// header gives (`None` where it has none, or `bytes` are no Phantom dump).
pub fn phantom_box(bytes: &[u8]) -> Option<[f64; 6]> {
    let (header, _, _) = phantom_header(bytes, Path::new("")).ok()?;
    let get = |name: &str| header.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
    let b = [
        get("xmin")?,
        get("xmax")?,
        get("ymin")?,
        get("ymax")?,
        get("zmin")?,
        get("zmax")?,
    ];
    (b[0] < b[1] && b[2] < b[3] && b[4] < b[5] && b.iter().all(|v| v.is_finite())).then_some(b)
}

fn read_phantom(bytes: &[u8], path: &Path) -> Result<Points> {
    let (header, mut r, real) = phantom_header(bytes, path)?;
    let sizes = phantom_sizes(real);
    let get = |name: &str| header.iter().find(|(n, _)| n == name).map(|(_, v)| *v);
    let hfact = get("hfact").ok_or_else(|| r.error(r.pos, "the header has no hfact".into()))?;
    let mass_of_gas =
        get("massoftype").ok_or_else(|| r.error(r.pos, "the header has no massoftype".into()))?;
    let blocks = r.i32("the block count")?;
    if !(1..=64).contains(&blocks) {
        return Err(r.error(r.pos, format!("{blocks} blocks: not a dump topocast reads")));
    }
    let mut layout = Vec::new();
    for b in 0..blocks {
        let rec = r.next(&format!("block {b}'s sizes"))?;
        if rec.len() < 8 + 32 {
            return Err(r.error(
                r.pos,
                format!("block {b}'s size record has {} bytes", rec.len()),
            ));
        }
        let n = i64::from_le_bytes(rec[..8].try_into().unwrap_or([0; 8]));
        let counts: Vec<usize> = (0..8)
            .map(|k| {
                i32::from_le_bytes(rec[8 + 4 * k..12 + 4 * k].try_into().unwrap_or([0; 4])).max(0)
                    as usize
            })
            .collect();
        if !(0..=1 << 31).contains(&n) {
            return Err(r.error(r.pos, format!("block {b}: {n} particles")));
        }
        layout.push((n as usize, counts));
    }
    // Block 0: the particles; later blocks (sink particles) are read past.
    let mut arrays: Vec<(String, Vec<f64>)> = Vec::new();
    for (b, (n, counts)) in layout.iter().enumerate() {
        for (kind, count) in counts.iter().enumerate() {
            for _ in 0..*count {
                let tag = tags(r.next("an array tag")?)
                    .into_iter()
                    .next()
                    .unwrap_or_default();
                let data = r.next(&format!("array {tag}"))?;
                if b > 0 {
                    continue;
                }
                let size = sizes[kind];
                if data.len() < n * size {
                    return Err(r.error(
                        r.pos,
                        format!("array {tag}: {} bytes for {n} values of {size}", data.len()),
                    ));
                }
                arrays.push((
                    tag,
                    data.chunks_exact(size)
                        .take(*n)
                        .map(|v| phantom_value(v, kind, real))
                        .collect(),
                ));
            }
        }
    }
    let n = layout[0].0;
    let column = |name: &str| arrays.iter().find(|(t, _)| t == name).map(|(_, v)| v);
    let (Some(x), Some(y), Some(z), Some(h)) = (column("x"), column("y"), column("z"), column("h"))
    else {
        return Err(r.error(r.pos, "the dump lacks x, y, z or h".into()));
    };
    let positions = (0..n)
        .map(|i| [x[i] as f32, y[i] as f32, z[i] as f32])
        .collect();
    // M4 cubic spline: support 2h.
    let support = h.iter().map(|h| (2.0 * h) as f32).collect();
    let mut points = Points {
        positions,
        support: Some(support),
        fields: Vec::new(),
    };
    let mass: Vec<f64> = vec![mass_of_gas; n];
    let density: Vec<f64> = h
        .iter()
        .map(|h| mass_of_gas * (hfact / h).powi(3))
        .collect();
    points.add("mass", 1, mass);
    points.add("density", 1, density);
    if let (Some(vx), Some(vy), Some(vz)) = (column("vx"), column("vy"), column("vz")) {
        let v: Vec<f64> = (0..n).flat_map(|i| [vx[i], vy[i], vz[i]]).collect();
        points.add("velocity", 3, v);
    }
    for (tag, v) in &arrays {
        match tag.as_str() {
            "x" | "y" | "z" | "vx" | "vy" | "vz" => {}
            "h" => points.add("smoothing_length", 1, v.clone()),
            _ => points.add(tag, 1, v.clone()),
        }
    }
    Ok(points)
}

/// Loading lives with the formats, so that the particle set knows none of them.
impl ParticleSet {
    /// Loads CSV (`.csv`) or binary (anything else whose first bytes are
    /// `TPCS`). The set is validated; on any error nothing is returned.
    ///
    /// ```no_run
    /// let set = topocast::ParticleSet::load(std::path::Path::new("particles.csv"))?;
    /// println!("{} particles", set.len());
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &LoadOptions::default())
    }

    /// Loads any format topocast reads (recognised from the first bytes):
    /// its binary, legacy VTK, partio bgeo, else CSV. `options.support_radius`
    /// gives every particle that radius (files without one need it).
    ///
    /// ```no_run
    /// use topocast::data::formats::LoadOptions;
    /// let options = LoadOptions { support_radius: Some(0.02), ..Default::default() };
    /// let set = topocast::ParticleSet::load_with(std::path::Path::new("frame.vtk"), &options)?;
    /// println!("{} particles, fields {:?}", set.len(), set.field_names());
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes_as(detect(&bytes), &bytes, path, options)
    }

    /// Reads `bytes` as `format` (what `load_with` does after reading the
    /// file and `formats::detect`; the fuzz targets call it with one format
    /// each). `path` only names the input in errors. Validated as `load_with`.
    pub fn from_bytes_as(
        format: Format,
        bytes: &[u8],
        path: &Path,
        options: &LoadOptions,
    ) -> Result<Self> {
        let mut set = match format {
            Format::TopocastBinary => Self::from_binary(bytes, path)?,
            Format::Vtk | Format::Bgeo | Format::Phantom => load_as(format, bytes, path, options)?,
            Format::Csv => Self::from_csv(bytes, path)?,
        };
        if let Some(r) = options.support_radius {
            if !(r.is_finite() && r > 0.0) {
                return Err(Error::Invalid(format!(
                    "--support-radius {r}: give a positive radius"
                )));
            }
            set.support = vec![r; set.len()];
        }
        set.validate().map_err(|e| match e {
            Error::Invalid(m) => Error::Invalid(format!("{}: {m}", path.display())),
            other => other,
        })?;
        Ok(set)
    }
}
