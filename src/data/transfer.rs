//! 1-D transfer functions: linear colour and opacity per reference step over
//! a value domain, sampled into a table that every method reads the same way.

use crate::error::{Error, Result};
use std::path::Path;

/// Entries of the sampled table (GPU and CPU interpolate between them).
pub const TABLE_SIZE: usize = 256;

/// A piecewise-linear transfer function: control points over a field-value domain.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TransferFunction {
    /// The preset name, or the file stem for one loaded from a file.
    pub name: String,
    /// Field values mapped to the first and last table entry.
    pub domain: [f32; 2],
    /// (position in [0, 1] of the domain, linear r, g, b, opacity per reference step).
    pub points: Vec<[f32; 5]>,
}

/// The built-in presets, by name.
pub const PRESETS: &[&str] = &["coolwarm", "viridis", "fire", "ocean", "grey"];

impl TransferFunction {
    /// One of the built-in [`PRESETS`] over `domain`; an error for an unknown name.
    ///
    /// ```
    /// let tf = topocast::TransferFunction::preset("viridis", [0.0, 1000.0])?;
    /// assert!(topocast::TransferFunction::preset("no such preset", [0.0, 1.0]).is_err());
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn preset(name: &str, domain: [f32; 2]) -> Result<Self> {
        let points: Vec<[f32; 5]> = match name {
            "coolwarm" => vec![
                [0.0, 0.10, 0.25, 0.90, 0.020],
                [0.3, 0.30, 0.55, 0.95, 0.015],
                [0.5, 0.90, 0.90, 0.85, 0.060],
                [0.7, 0.95, 0.45, 0.25, 0.015],
                [1.0, 0.75, 0.05, 0.10, 0.020],
            ],
            "viridis" => vec![
                [0.0, 0.07, 0.00, 0.10, 0.010],
                [0.25, 0.07, 0.20, 0.35, 0.015],
                [0.5, 0.03, 0.40, 0.33, 0.030],
                [0.75, 0.30, 0.70, 0.15, 0.040],
                [1.0, 0.95, 0.85, 0.02, 0.050],
            ],
            "fire" => vec![
                [0.0, 0.0, 0.0, 0.0, 0.0],
                [0.3, 0.6, 0.05, 0.0, 0.06],
                [0.6, 1.0, 0.40, 0.0, 0.14],
                [1.0, 1.0, 1.0, 0.7, 0.25],
            ],
            "ocean" => vec![
                [0.0, 0.0, 0.05, 0.20, 0.02],
                [0.5, 0.0, 0.35, 0.60, 0.08],
                [1.0, 0.70, 0.95, 1.00, 0.20],
            ],
            "grey" => vec![[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0, 0.2]],
            other => {
                return Err(Error::Invalid(format!(
                    "unknown transfer-function preset '{other}'; choose one of {}",
                    PRESETS.join(", ")
                )))
            }
        };
        Ok(TransferFunction {
            name: name.to_string(),
            domain,
            points,
        })
    }

    /// Loads the small text format:
    /// ```text
    /// # comment
    /// domain 0.0 1.0          (optional; otherwise the caller's domain)
    /// 0.0  0.1 0.2 0.9  0.05  (position r g b opacity), two or more lines
    /// ```
    pub fn load(path: &Path, default_domain: [f32; 2]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut domain = default_domain;
        let mut points = Vec::new();
        let err = |line: usize, column: usize, message: String| Error::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message,
        };
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let words: Vec<&str> = line.split_whitespace().collect();
            let nums = |ws: &[&str], first_col: usize| -> Result<Vec<f32>> {
                ws.iter()
                    .enumerate()
                    .map(|(k, w)| {
                        w.parse::<f32>()
                            .ok()
                            .filter(|v| v.is_finite())
                            .ok_or_else(|| {
                                err(
                                    i + 1,
                                    first_col + k,
                                    format!("'{w}' is not a finite number"),
                                )
                            })
                    })
                    .collect()
            };
            if words[0] == "domain" {
                if words.len() != 3 {
                    return Err(err(i + 1, 1, "expected 'domain MIN MAX'".into()));
                }
                let v = nums(&words[1..], 2)?;
                if !(v[1] > v[0]) {
                    return Err(err(i + 1, 2, "domain MAX must exceed MIN".into()));
                }
                domain = [v[0], v[1]];
            } else {
                if words.len() != 5 {
                    return Err(err(
                        i + 1,
                        1,
                        format!(
                            "expected 5 numbers (position r g b opacity), found {}",
                            words.len()
                        ),
                    ));
                }
                let v = nums(&words, 1)?;
                if !(0.0..=1.0).contains(&v[0]) {
                    return Err(err(i + 1, 1, "position must lie in [0, 1]".into()));
                }
                for (k, c) in v[1..].iter().enumerate() {
                    if !(0.0..=1.0).contains(c) {
                        return Err(err(
                            i + 1,
                            k + 2,
                            "colour and opacity must lie in [0, 1]".into(),
                        ));
                    }
                }
                points.push([v[0], v[1], v[2], v[3], v[4]]);
            }
        }
        if points.len() < 2 {
            return Err(err(
                text.lines().count().max(1),
                1,
                "a transfer function needs at least two control points".into(),
            ));
        }
        points.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "file".into());
        Ok(TransferFunction {
            name,
            domain,
            points,
        })
    }

    /// The table every method samples: `TABLE_SIZE` RGBA entries, opacity
    /// clamped below 1 so that the step correction stays finite.
    pub fn table(&self) -> Vec<[f32; 4]> {
        (0..TABLE_SIZE)
            .map(|i| {
                let u = i as f32 / (TABLE_SIZE - 1) as f32;
                let pts = &self.points;
                let mut c = [pts[0][1], pts[0][2], pts[0][3], pts[0][4]];
                if u >= pts[pts.len() - 1][0] {
                    let p = pts[pts.len() - 1];
                    c = [p[1], p[2], p[3], p[4]];
                } else {
                    for w in pts.windows(2) {
                        if u >= w[0][0] && u <= w[1][0] {
                            let span = (w[1][0] - w[0][0]).max(f32::MIN_POSITIVE);
                            let f = (u - w[0][0]) / span;
                            for k in 0..4 {
                                c[k] = w[0][k + 1] + (w[1][k + 1] - w[0][k + 1]) * f;
                            }
                            break;
                        }
                    }
                }
                c[3] = c[3].clamp(0.0, 0.999);
                c
            })
            .collect()
    }
}
