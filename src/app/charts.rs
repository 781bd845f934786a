//! The charts `topocast bench` writes: speed against accuracy (with the Pareto
//! front) and scaling with particle count and image size (with log-log
//! slopes). Drawn by `plotters` into an RGB buffer, encoded by `image`; text
//! needs a TrueType font from the system (fonts-dejavu-core, or `TOPOCAST_FONT`).

use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const FAMILY: &str = "sans-serif";
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers the chart font once per process.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let candidates: Vec<String> = std::env::var("TOPOCAST_FONT")
                .into_iter()
                .chain(FONT_PATHS.iter().map(|s| s.to_string()))
                .collect();
            for path in &candidates {
                if let Ok(bytes) = std::fs::read(path) {
                    // plotters keeps fonts for the whole process: leak the bytes once.
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                        return Ok(());
                    }
                }
            }
            Err(format!(
                "no TrueType font for chart labels (looked for {}); install fonts-dejavu-core or set TOPOCAST_FONT to a .ttf",
                candidates.join(", ")
            ))
        })
        .clone()
        .map_err(Error::Unsupported)
}

/// A log-axis tick with at most three significant digits (plotters prints the raw float).
fn tick(v: &f64) -> String {
    let v = *v;
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let magnitude = v.abs().log10().floor();
    if !(-3.0..5.0).contains(&magnitude) {
        return format!("{v:.0e}");
    }
    let decimals = (2.0 - magnitude).max(0.0) as usize;
    let text = format!("{v:.decimals$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// A line in the legend under `label`, with a dot at each point if `markers`.
fn labelled_line<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    label: String,
    markers: bool,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
        .map_err(chart_error)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
    if markers {
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(chart_error)?;
    }
    Ok(())
}

/// The series legend every chart draws, in one style.
fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, font_size))
        .draw()
        .map_err(chart_error)
}

fn chart_error(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("chart: {e}"))
}

fn save_png(path: &Path, buffer: Vec<u8>, (w, h): (u32, u32)) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buffer)
        .ok_or_else(|| Error::Invalid("chart buffer has the wrong size".into()))?;
    img.save(path)
        .map_err(|e| Error::io(path, std::io::Error::other(e.to_string())))
}

/// One point of the speed-versus-accuracy chart.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TradeoffPoint {
    pub scene: String,
    /// The series it belongs to (e.g. "methods", "LOD bias", "step"): one colour each.
    pub series: String,
    pub label: String,
    pub cast_ms: f64,
    pub rmse: f64,
}

/// Errors below this are one accuracy: f32 against f64 rounding (about 4e-7
/// RMSE here), not a difference a method can be ranked by.
pub const RMSE_TIE: f64 = 1e-5;

/// The points no other point beats in both time and error (smaller is better
/// in both; errors below [`RMSE_TIE`] count as equal).
pub fn pareto_front(points: &[TradeoffPoint]) -> Vec<usize> {
    let err = |i: usize| points[i].rmse.max(RMSE_TIE);
    let mut order: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].cast_ms.is_finite() && points[i].rmse.is_finite())
        .collect();
    order.sort_by(|&a, &b| {
        err(a)
            .total_cmp(&err(b))
            .then(points[a].cast_ms.total_cmp(&points[b].cast_ms))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in order {
        if points[i].cast_ms < best {
            best = points[i].cast_ms;
            front.push(i);
        }
    }
    front
}

fn palette(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    COLOURS[i % COLOURS.len()]
}

/// Log bounds around positive values, padded by a factor.
fn log_bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (1e-3, 1.0);
    }
    (lo / 2.0, hi * 2.0)
}

/// RMSE of an exact match is 0, which a log axis cannot show: such points sit at this floor.
pub const RMSE_FLOOR: f64 = 1e-8;

/// Cast time against RMSE, one panel per scene, log axes, Pareto front per scene.
pub fn speed_vs_accuracy(path: &Path, title: &str, points: &[TradeoffPoint]) -> Result<()> {
    ensure_font()?;
    let mut scenes: Vec<&str> = points.iter().map(|p| p.scene.as_str()).collect();
    scenes.sort();
    scenes.dedup();
    let mut series: Vec<&str> = points.iter().map(|p| p.series.as_str()).collect();
    series.sort();
    series.dedup();
    let panels = scenes.len().max(1) as u32;
    let size = (560 * panels, 520);
    let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(chart_error)?;
        let root = root.titled(title, (FAMILY, 20)).map_err(chart_error)?;
        let areas = root.split_evenly((1, panels as usize));
        for (scene, area) in scenes.iter().zip(areas.iter()) {
            let mine: Vec<TradeoffPoint> = points
                .iter()
                .filter(|p| p.scene == *scene)
                .map(|p| TradeoffPoint {
                    rmse: p.rmse.max(RMSE_FLOOR),
                    ..p.clone()
                })
                .collect();
            let (x0, x1) = log_bounds(mine.iter().map(|p| p.rmse));
            let (y0, y1) = log_bounds(mine.iter().map(|p| p.cast_ms));
            let mut chart = ChartBuilder::on(area)
                .caption(*scene, (FAMILY, 18))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(chart_error)?;
            chart
                .configure_mesh()
                .x_desc("RMSE against the f64 reference")
                .y_desc("cast ms (median)")
                .x_label_formatter(&|v| format!("{v:.0e}"))
                .y_label_formatter(&tick)
                .label_style((FAMILY, 12))
                .draw()
                .map_err(chart_error)?;
            let front = pareto_front(&mine);
            let front_line: Vec<(f64, f64)> = front
                .iter()
                .map(|&i| (mine[i].rmse, mine[i].cast_ms))
                .collect();
            labelled_line(&mut chart, front_line, BLACK, "Pareto front".into(), false)?;
            for (si, s) in series.iter().enumerate() {
                let colour = palette(si);
                let pts: Vec<&TradeoffPoint> = mine.iter().filter(|p| p.series == *s).collect();
                if pts.is_empty() {
                    continue;
                }
                // The tolerance sweep is a curve: its points in the sweep's order.
                if *s == "tolerance" {
                    let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.rmse, p.cast_ms)).collect();
                    chart
                        .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                        .map_err(chart_error)?;
                }
                chart
                    .draw_series(pts.iter().map(|p| {
                        EmptyElement::at((p.rmse, p.cast_ms))
                            + Circle::new((0, 0), 4, colour.filled())
                            + Text::new(p.label.clone(), (6, -6), (FAMILY, 11))
                    }))
                    .map_err(chart_error)?
                    .label(s.to_string())
                    .legend(move |(x, y)| Circle::new((x + 8, y), 4, colour.filled()));
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;
        }
        root.present().map_err(chart_error)?;
    }
    save_png(path, buffer, size)
}

/// One measured series of the scaling chart: (x, time ms, memory bytes) per point.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScalingSeries {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// Least-squares slope of log y against log x (the exponent of a power law).
pub fn log_log_slope(points: &[(f64, f64)]) -> Option<f64> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if logs.len() < 2 {
        return None;
    }
    let n = logs.len() as f64;
    let mx = logs.iter().map(|p| p.0).sum::<f64>() / n;
    let my = logs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Time and memory against particle count (left) and pixel count (right), log axes,
/// each series' legend with its log-log slope.
pub fn scaling(
    path: &Path,
    title: &str,
    by_particles: &[ScalingSeries],
    by_pixels: &[ScalingSeries],
) -> Result<()> {
    ensure_font()?;
    let size = (1120u32, 900u32);
    let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(chart_error)?;
        let root = root.titled(title, (FAMILY, 20)).map_err(chart_error)?;
        let areas = root.split_evenly((2, 2));
        let panels: [(&[ScalingSeries], &str, bool); 4] = [
            (by_particles, "particles", false),
            (by_pixels, "pixels", false),
            (by_particles, "particles", true),
            (by_pixels, "pixels", true),
        ];
        for ((series, x_name, memory), area) in panels.iter().zip(areas.iter()) {
            let value = |p: &(f64, f64, f64)| if *memory { p.2 / (1 << 20) as f64 } else { p.1 };
            let (x0, x1) = log_bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
            let (y0, y1) = log_bounds(series.iter().flat_map(|s| s.points.iter().map(value)));
            let y_name = if *memory {
                "GPU memory MiB"
            } else {
                "frame ms (build + cast, median)"
            };
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{y_name} against {x_name}"), (FAMILY, 16))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(chart_error)?;
            chart
                .configure_mesh()
                .x_desc(*x_name)
                .y_desc(y_name)
                .x_label_formatter(&|v| format!("{v:.0e}"))
                .y_label_formatter(&tick)
                .label_style((FAMILY, 12))
                .draw()
                .map_err(chart_error)?;
            for (si, s) in series.iter().enumerate() {
                let colour = palette(si);
                let pts: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, value(p))).collect();
                let slope = log_log_slope(&pts)
                    .map(|k| format!(" (slope {k:.2})"))
                    .unwrap_or_default();
                labelled_line(&mut chart, pts, colour, format!("{}{slope}", s.label), true)?;
            }
            legend(&mut chart, SeriesLabelPosition::UpperLeft, 12)?;
        }
        root.present().map_err(chart_error)?;
    }
    save_png(path, buffer, size)
}

/// One slab shape of the slab sweep, as the chart needs it.
#[derive(Clone, Debug)]
pub struct SlabShapePoint {
    pub edge: u32,
    pub slices: u32,
    /// None where the shape did not fit the device (not run).
    pub cast_ms: Option<f64>,
    /// (model, occupancy) for each model the shape fits.
    pub occupancy: Vec<(String, f64)>,
}

/// Cast time (left) and modelled occupancy (right) against slices per slab,
/// one line per slab edge (and per model on the right).
pub fn slab_sweep(path: &Path, title: &str, points: &[SlabShapePoint]) -> Result<()> {
    ensure_font()?;
    let size = (1120u32, 480u32);
    let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
    let mut edges: Vec<u32> = points.iter().map(|p| p.edge).collect();
    edges.sort();
    edges.dedup();
    let mut models: Vec<String> = points
        .iter()
        .flat_map(|p| p.occupancy.iter().map(|(m, _)| m.clone()))
        .collect();
    models.sort();
    models.dedup();
    let max_slices = points.iter().map(|p| p.slices).max().unwrap_or(1) as f64;
    {
        let root = BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area();
        root.fill(&WHITE).map_err(chart_error)?;
        let root = root.titled(title, (FAMILY, 16)).map_err(chart_error)?;
        let areas = root.split_evenly((1, 2));
        let (y0, y1) = log_bounds(points.iter().filter_map(|p| p.cast_ms));
        let mut chart = ChartBuilder::on(&areas[0])
            .caption("cast ms against slices per slab", (FAMILY, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..max_slices + 0.5, (y0..y1).log_scale())
            .map_err(chart_error)?;
        chart
            .configure_mesh()
            .x_desc("slices per slab")
            .y_desc("cast ms (median)")
            .y_label_formatter(&tick)
            .label_style((FAMILY, 12))
            .draw()
            .map_err(chart_error)?;
        for (ei, edge) in edges.iter().enumerate() {
            let colour = palette(ei);
            let line: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.edge == *edge)
                .filter_map(|p| Some((p.slices as f64, p.cast_ms?)))
                .collect();
            if line.is_empty() {
                continue;
            }
            labelled_line(
                &mut chart,
                line,
                colour,
                format!("{edge}x{edge} rays"),
                true,
            )?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;

        let mut chart = ChartBuilder::on(&areas[1])
            .caption("modelled occupancy (registers left out)", (FAMILY, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..max_slices + 0.5, 0.0..1.0)
            .map_err(chart_error)?;
        chart
            .configure_mesh()
            .x_desc("slices per slab")
            .y_desc("occupancy")
            .label_style((FAMILY, 12))
            .draw()
            .map_err(chart_error)?;
        let mut k = 0;
        for model in &models {
            for edge in &edges {
                let line: Vec<(f64, f64)> = points
                    .iter()
                    .filter(|p| p.edge == *edge)
                    .filter_map(|p| {
                        let o = p.occupancy.iter().find(|(m, _)| m == model)?;
                        Some((p.slices as f64, o.1))
                    })
                    .collect();
                if line.is_empty() {
                    continue;
                }
                let colour = palette(k);
                k += 1;
                labelled_line(
                    &mut chart,
                    line,
                    colour,
                    format!("{model}, {edge}x{edge}"),
                    false,
                )?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 11)?;
        root.present().map_err(chart_error)?;
    }
    save_png(path, buffer, size)
}

/// A `width x height` strip of text (white on dark grey, one row per line) as RGBA8 bytes, for
/// the on-screen readout of `topocast view`; the same font as the charts.
pub fn text_strip(width: u32, height: u32, text: &str) -> Result<Vec<u8>> {
    ensure_font()?;
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&RGBColor(24, 24, 28))
            .map_err(|e| Error::Unsupported(e.to_string()))?;
        let lines: Vec<&str> = text.lines().collect();
        let line_height = height as f64 / lines.len().max(1) as f64;
        let style = (FAMILY, (line_height * 0.72).max(8.0))
            .into_font()
            .color(&RGBColor(235, 235, 235));
        for (k, line) in lines.iter().enumerate() {
            root.draw_text(
                line,
                &style,
                (6, (k as f64 * line_height + 0.18 * line_height) as i32),
            )
            .map_err(|e| Error::Unsupported(e.to_string()))?;
        }
        root.present()
            .map_err(|e| Error::Unsupported(e.to_string()))?;
    }
    Ok(rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect())
}

/// A vertical colour bar, `width x height` RGBA8 on the renders' dark
/// background: `colours` (linear RGB, the transfer function's table from
/// its domain's low end) from bottom to top, labelled with `label` and five
/// values across `domain`.
pub fn colorbar_strip(
    width: u32,
    height: u32,
    colours: &[[f32; 3]],
    domain: [f32; 2],
    label: &str,
) -> Result<Vec<u8>> {
    ensure_font()?;
    let srgb = crate::render::linear_to_srgb8;
    let bg = crate::render::BACKGROUND.map(srgb);
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        let err = |e: plotters::drawing::DrawingAreaErrorKind<_>| Error::Unsupported(e.to_string());
        root.fill(&RGBColor(bg[0], bg[1], bg[2])).map_err(err)?;
        let font = (height as f64 / 28.0).clamp(9.0, 16.0);
        let style = (FAMILY, font).into_font().color(&RGBColor(235, 235, 235));
        let top = (font * 2.0) as i32;
        let bottom = height as i32 - (font * 0.8) as i32;
        let (x0, x1) = (6, 6 + (width as i32 / 5).max(8));
        let span = (bottom - top).max(1);
        for y in top..bottom {
            let t = (bottom - 1 - y) as f32 / (span - 1).max(1) as f32;
            let c =
                colours[((t * (colours.len() - 1) as f32).round() as usize).min(colours.len() - 1)];
            let c = c.map(srgb);
            root.draw(&Rectangle::new(
                [(x0, y), (x1, y + 1)],
                RGBColor(c[0], c[1], c[2]).filled(),
            ))
            .map_err(err)?;
        }
        root.draw_text(label, &style, (4, (font * 0.4) as i32))
            .map_err(err)?;
        for k in 0..5 {
            let t = k as f32 / 4.0;
            let v = domain[0] + t * (domain[1] - domain[0]);
            let y = bottom - 1 - (t * (span - 1) as f32) as i32;
            root.draw(&PathElement::new(
                vec![(x1, y), (x1 + 4, y)],
                RGBColor(235, 235, 235),
            ))
            .map_err(err)?;
            root.draw_text(&tick_label(v), &style, (x1 + 7, y - (font * 0.45) as i32))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect())
}

/// A colour bar's value: plain with three decimals where that reads well, else scientific.
fn tick_label(v: f32) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".into()
        } else {
            s.to_string()
        }
    } else {
        format!("{v:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(cast_ms: f64, rmse: f64) -> TradeoffPoint {
        TradeoffPoint {
            scene: "s".into(),
            series: "m".into(),
            label: String::new(),
            cast_ms,
            rmse,
        }
    }

    #[test]
    fn pareto_front_keeps_only_undominated_points() {
        let pts = [
            point(10.0, 1e-3),
            point(5.0, 1e-2),
            point(12.0, 1e-2), // dominated by the second
            point(20.0, 1e-6),
            point(30.0, 1e-5), // dominated by the fourth
        ];
        assert_eq!(pareto_front(&pts), vec![3, 0, 1]);
        // Exact methods tie: only the fastest of them is on the front.
        let exact = [point(30.0, 3.71e-7), point(10.0, 3.72e-7), point(5.0, 1e-2)];
        assert_eq!(pareto_front(&exact), vec![1, 2]);
    }

    #[test]
    fn ticks_are_short() {
        assert_eq!(tick(&0.6000000001), "0.6");
        assert_eq!(tick(&1234.4), "1234");
        assert_eq!(tick(&12.5), "12.5");
        assert_eq!(tick(&1e-6), "1e-6");
    }

    #[test]
    fn slope_of_a_power_law() {
        let pts: Vec<(f64, f64)> = [1e4, 1e5, 1e6].iter().map(|&x| (x, 3.0 * x)).collect();
        assert!((log_log_slope(&pts).unwrap() - 1.0).abs() < 1e-12);
        let quad: Vec<(f64, f64)> = [2.0, 4.0, 8.0].iter().map(|&x| (x, x * x)).collect();
        assert!((log_log_slope(&quad).unwrap() - 2.0).abs() < 1e-12);
        assert!(log_log_slope(&[(1.0, 1.0)]).is_none());
    }
}
