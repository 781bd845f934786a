//! `topocast bench`: every method on every scene in one process on one
//! device, warm-up then the median and spread of N timed runs (GPU
//! timestamps; CPU wall clock for the reference), each row with its error
//! against the reference image of the same camera and transfer function.

use crate::error::{Error, Result};
use crate::gpu::{Context, GpuTimer};
use crate::grid::{GpuParticles, UniformGrid};
use crate::metrics::{self, ImageError};
use crate::render::basic::{BasicRenderer, FrameTarget};
use crate::render::tc::{TcRenderer, TcSwitches, TcTarget};
use crate::render::{reference, RenderSettings};
use crate::scenes;
use crate::stats::stage_ms;
use serde::Serialize;
use std::path::{Path, PathBuf};

pub struct BenchOptions {
    pub scenes: Vec<String>,
    pub width: u32,
    pub height: u32,
    pub runs: usize,
    pub warmup: usize,
    pub out_dir: PathBuf,
    /// Camera distances, as factors of each scene's own view distance (1 = the scene's camera);
    /// the whole grid runs once per distance.
    pub camera_distances: Vec<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Spread {
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

impl Spread {
    pub fn of(samples: &[f64]) -> Self {
        let mut s = samples.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        let n = s.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Spread {
            median_ms: median,
            min_ms: s.first().copied().unwrap_or(f64::NAN),
            max_ms: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub scene: String,
    pub method: String,
    /// The camera's distance as a factor of the scene's own view distance.
    pub camera_distance: f64,
    pub particles: usize,
    pub runs: usize,
    pub timing_source: String,
    /// Median of the whole frame (build + cast).
    pub median_ms: f64,
    pub build: Spread,
    pub cast: Spread,
    pub total: Spread,
    pub error: Option<ImageError>,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
}

/// What one method's timed runs on one scene gave, before it becomes a row.
pub struct Measured {
    pub method: String,
    pub runs: usize,
    pub timing_source: String,
    pub build: Spread,
    pub cast: Spread,
    pub total: Spread,
    pub error: ImageError,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
}

impl BenchRow {
    pub fn new(scene: &str, camera_distance: f64, particles: usize, m: Measured) -> Self {
        BenchRow {
            scene: scene.to_string(),
            method: m.method,
            camera_distance,
            particles,
            runs: m.runs,
            timing_source: m.timing_source,
            median_ms: m.total.median_ms,
            build: m.build,
            cast: m.cast,
            total: m.total,
            error: Some(m.error),
            memory_bytes: m.memory_bytes,
            fallbacks: m.fallbacks,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchResults {
    pub device: String,
    pub driver: String,
    pub api_version: String,
    pub date: String,
    pub commit: String,
    pub width: u32,
    pub height: u32,
    pub runs: usize,
    pub warmup: usize,
    pub rows: Vec<BenchRow>,
}

/// Runs `frame` `warmup + runs` times and returns the spread of the timed runs'
/// build, cast and build + cast (stage names as the frame's timer reports them).
fn timed_runs(
    warmup: usize,
    runs: usize,
    progress: &indicatif::ProgressBar,
    mut frame: impl FnMut() -> Result<Vec<(String, f64)>>,
) -> Result<(Spread, Spread, Spread)> {
    let (mut build, mut cast, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for run in 0..warmup + runs {
        let t = frame()?;
        if run >= warmup {
            let get = |k: &str| stage_ms(&t, k);
            build.push(get("build"));
            cast.push(get("cast"));
            total.push(get("build") + get("cast"));
        }
        progress.inc(1);
    }
    Ok((Spread::of(&build), Spread::of(&cast), Spread::of(&total)))
}

fn commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

pub fn run(ctx: &Context, options: &BenchOptions) -> Result<BenchResults> {
    std::fs::create_dir_all(&options.out_dir).map_err(|e| Error::io(&options.out_dir, e))?;
    let basic = BasicRenderer::new(ctx)?;
    let tc = TcRenderer::new(ctx)?;
    // Table 1's columns: tc, then each mechanism removed on its own.
    let tc_variants = [
        TcSwitches::default(),
        TcSwitches {
            node_cache: false,
            ..Default::default()
        },
        TcSwitches {
            influence_cache: false,
            ..Default::default()
        },
        TcSwitches {
            slab_cache: false,
            ..Default::default()
        },
        TcSwitches {
            lod: false,
            ..Default::default()
        },
    ];
    let total_steps = (options.scenes.len() * options.camera_distances.len()) as u64
        * (options.runs + options.warmup + 1) as u64
        * (2 + tc_variants.len() as u64);
    let progress = indicatif::ProgressBar::new(total_steps);
    progress.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows = Vec::new();
    for name in &options.scenes {
        let scene = scenes::by_name(name, scenes::DEFAULT_SEED)?;
        let field = scene.particles.select_field(Some(&scene.field))?.1.to_vec();
        for &distance in &options.camera_distances {
            let camera = scene.camera.moved_away(distance)?;
            bench_view(
                ctx,
                options,
                &basic,
                &tc,
                &tc_variants,
                &progress,
                &scene,
                &field,
                camera,
                distance,
                &mut rows,
            )?;
        }
    }
    progress.finish_and_clear();
    let info = ctx.info();
    let results = BenchResults {
        device: info.name.clone(),
        driver: format!("{} {}", info.driver_name, info.driver_info),
        api_version: info.api_version.clone(),
        date: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        commit: commit(),
        width: options.width,
        height: options.height,
        runs: options.runs,
        warmup: options.warmup,
        rows,
    };
    write_outputs(&results, &options.out_dir)?;
    Ok(results)
}

/// Every method on one scene from one camera: the reference once, then basic, tc and its switches.
#[allow(clippy::too_many_arguments)]
fn bench_view(
    ctx: &Context,
    options: &BenchOptions,
    basic: &BasicRenderer,
    tc: &TcRenderer,
    tc_variants: &[TcSwitches],
    progress: &indicatif::ProgressBar,
    scene: &scenes::Scene,
    field: &[f32],
    camera: crate::Camera,
    distance: f64,
    rows: &mut Vec<BenchRow>,
) -> Result<()> {
    let name = &scene.name;
    {
        let settings = RenderSettings::for_particles(
            &scene.particles,
            camera,
            scene.transfer.clone(),
            options.width,
            options.height,
        );

        // The reference: the ground truth of this scene and camera.
        progress.set_message(format!("{name}: reference"));
        let mut ref_times = Vec::new();
        let mut ref_build = Vec::new();
        let mut ref_cast = Vec::new();
        let mut reference_image = None;
        let ref_runs = options.runs.clamp(1, 3);
        for _ in 0..ref_runs {
            let (img, report) = reference::render(&scene.particles, &field, &settings)?;
            let get = |k: &str| stage_ms(&report.timings_ms, k);
            ref_build.push(get("build"));
            ref_cast.push(get("cast"));
            ref_times.push(get("build") + get("cast"));
            reference_image = Some(img);
            progress.inc(((options.runs + options.warmup + 1) / ref_runs) as u64);
        }
        let reference_image = reference_image.expect("at least one reference run");
        let particles = scene.particles.len();
        rows.push(BenchRow::new(
            name,
            distance,
            particles,
            Measured {
                method: "reference".into(),
                runs: ref_runs,
                timing_source: format!("CPU wall clock, {} threads", rayon::current_num_threads()),
                build: Spread::of(&ref_build),
                cast: Spread::of(&ref_cast),
                total: Spread::of(&ref_times),
                error: metrics::compare(&reference_image, &reference_image)?,
                memory_bytes: 0,
                fallbacks: Vec::new(),
            },
        ));

        // basic: buffers allocated once, warm-up frames, then timed frames.
        progress.set_message(format!("{name}: basic"));
        let gpu = GpuParticles::upload(ctx, &scene.particles, &field)?;
        let grid = UniformGrid::new(ctx, gpu.count)?;
        let target = FrameTarget::new(ctx, options.width, options.height)?;
        let mut timer = GpuTimer::new(ctx, 8)?;
        let (build, cast, total) = timed_runs(options.warmup, options.runs, &progress, || {
            basic.render_frame(ctx, &gpu, &grid, &target, &settings, &mut timer)?;
            timer.read()
        })?;
        let image = target.read_image(ctx)?;
        let fallbacks = crate::render::flag_fallbacks(&target.read_flags(ctx)?, &settings);
        rows.push(BenchRow::new(
            name,
            distance,
            particles,
            Measured {
                method: "basic".into(),
                runs: options.runs,
                timing_source: "GPU timestamps".into(),
                build,
                cast,
                total,
                error: metrics::compare(&image, &reference_image)?,
                memory_bytes: gpu.bytes() + grid.bytes() + target.bytes(),
                fallbacks,
            },
        ));
        progress.inc(1);
        drop((gpu, grid, target));

        // tc and its switches: the octree is rebuilt inside every timed frame.
        let built = crate::octree::build_for(
            ctx,
            &tc.octree,
            &scene.particles,
            &field,
            crate::octree::DEFAULT_MAX_DEPTH,
        )?;
        let target = TcTarget::new(
            ctx,
            options.width,
            options.height,
            tc.shape.edge,
            crate::render::RenderMode::Dvr,
        )?;
        let leaf_edge = built.stats.root_edge / (1u32 << built.stats.depth) as f32;
        for switches in tc_variants {
            progress.set_message(format!("{name}: {}", switches.label()));
            let lod_idle = crate::render::tc::lod_cannot_engage(
                &scene.particles,
                &settings,
                switches,
                tc.shape,
                leaf_edge,
            );
            let (build, cast, total) = timed_runs(options.warmup, options.runs, &progress, || {
                tc.render_frame(
                    ctx,
                    &built.particles,
                    &built.tree,
                    &target,
                    &settings,
                    switches,
                    lod_idle,
                    &mut timer,
                )
            })?;
            let image = target.frame.read_image(ctx)?;
            let flags = target.frame.read_flags(ctx)?;
            rows.push(BenchRow::new(
                name,
                distance,
                particles,
                Measured {
                    method: switches.label(),
                    runs: options.runs,
                    timing_source: "GPU timestamps".into(),
                    build,
                    cast,
                    total,
                    error: metrics::compare(&image, &reference_image)?,
                    memory_bytes: built.particles.bytes() + built.tree.bytes() + target.bytes(),
                    fallbacks: crate::render::flag_fallbacks(&flags, &settings),
                },
            ));
            progress.inc(1);
        }
    }
    Ok(())
}

fn write_outputs(results: &BenchResults, dir: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(results).map_err(|e| Error::Invalid(e.to_string()))?;
    let path = dir.join("results.json");
    std::fs::write(&path, json + "\n").map_err(|e| Error::io(&path, e))?;
    let path = dir.join("table.md");
    std::fs::write(&path, table_markdown(results)).map_err(|e| Error::io(&path, e))
}

pub fn table_markdown(r: &BenchResults) -> String {
    let mut s = format!(
        "Device: {} ({}), Vulkan {}; {}x{}, median of {} runs after {} warm-up; commit {}; {}.\n\n",
        r.device, r.driver, r.api_version, r.width, r.height, r.runs, r.warmup, r.commit, r.date
    );
    s.push_str("| scene | camera | particles | method | build ms | cast ms | total ms (min-max) | RMSE | max abs | PSNR dB | px > 3 % | covered px > 3 % |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let e = row.error.as_ref();
        s.push_str(&format!(
            "| {} | {}x | {} | {} | {:.1} | {:.1} | {:.1} ({:.1}-{:.1}) | {} | {} | {} | {} | {} |\n",
            row.scene,
            row.camera_distance,
            row.particles,
            row.method,
            row.build.median_ms,
            row.cast.median_ms,
            row.total.median_ms,
            row.total.min_ms,
            row.total.max_ms,
            e.map(|e| format!("{:.2e}", e.rmse)).unwrap_or_default(),
            e.map(|e| format!("{:.2e}", e.max_abs)).unwrap_or_default(),
            e.map(|e| if e.psnr_db >= 200.0 {
                "exact".to_string()
            } else {
                format!("{:.1}", e.psnr_db)
            })
            .unwrap_or_default(),
            e.map(|e| format!("{:.3} %", 100.0 * e.frac_pixels_over_3pct))
                .unwrap_or_default(),
            e.map(|e| format!("{:.2} %", 100.0 * e.frac_covered_pixels_over_3pct))
                .unwrap_or_default(),
        ));
    }
    s
}
