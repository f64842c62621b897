//! Pictures of a workspace analysis: PNG scatter plots like the paper's Fig. 8 (plotters) and
//! point clouds for rerun (handed to the logger's `pbt-logger-points`, the only rerun user).

use crate::workspace::Run;
use anyhow::{bail, Context, Result};
use pbt_model::ArmSpec;
use pbt_scene::Aabb;
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Manipulability at which the colour scale saturates (the histogram's last bin).
const W_TOP: f64 = 0.012;

/// Where a TrueType font is looked for (text on the plots); `PBT_FONT` first.
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

fn register_font() -> Result<()> {
    let from_env = std::env::var_os("PBT_FONT").map(PathBuf::from);
    let candidates = from_env
        .into_iter()
        .chain(FONT_PATHS.iter().map(PathBuf::from));
    for path in candidates {
        if let Ok(bytes) = std::fs::read(&path) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return Ok(());
            }
        }
    }
    bail!(
        "no TrueType font for the plots' text: set PBT_FONT to a .ttf file (looked in {})",
        FONT_PATHS.join(", ")
    )
}

/// A viridis-like colour for manipulability `w` (dark blue = 0, yellow ≥ [`W_TOP`]).
fn colour(w: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = (w / W_TOP).clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The view's extent: the points and the arm's reach, a little margin.
fn extent(run: &Run, reach: f64) -> Aabb {
    let mut lo = [-reach, -reach, -0.1];
    let mut hi = [reach, reach, reach];
    for p in &run.stats.points {
        for k in 0..3 {
            lo[k] = lo[k].min(p.p[k]);
            hi[k] = hi[k].max(p.p[k]);
        }
    }
    Aabb::new(lo.map(|v| v - 0.05), hi.map(|v| v + 0.05))
}

fn reach(spec: &ArmSpec) -> f64 {
    let units: f64 = spec.units.iter().map(|u| u.t + 2.0 * u.l).sum();
    let host = spec.host.as_ref().map_or(0.0, |h| {
        h.dh.a.iter().map(|a| a.abs()).sum::<f64>() + h.dh.d.iter().sum::<f64>()
    });
    units + spec.tool_offset + host
}

/// One PNG per run in `dir` (`<scene>_<mode>.png`); returns how many were written.
pub fn write_pngs(dir: &Path, spec: &ArmSpec, runs: &[Run]) -> Result<usize> {
    register_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("--png {}", dir.display()))?;
    for run in runs {
        let file = dir.join(format!(
            "{}_{}.png",
            run.stats.scene.replace(['/', ' '], "_"),
            run.stats.mode
        ));
        draw(&file, spec, run).with_context(|| format!("plot {}", file.display()))?;
    }
    Ok(runs.len())
}

fn draw(file: &Path, spec: &ArmSpec, run: &Run) -> Result<()> {
    let (w, h) = (1500u32, 560u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let view = extent(run, reach(spec));
    let s = &run.stats;
    let title = format!(
        "{} · {} · {}: {} of {} samples free, {} voxels, {} component(s), largest {}",
        spec.name,
        s.scene,
        s.mode,
        s.n_free,
        s.n_samples,
        s.voxels,
        s.components,
        s.largest_component
    );
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(&title, ("sans-serif", 20))?;
        let views = [
            (0, 1, "x [m]", "y [m]", "top (x–y)"),
            (0, 2, "x [m]", "z [m]", "front (x–z)"),
            (1, 2, "y [m]", "z [m]", "side (y–z)"),
        ];
        for (area, (a, b, xl, yl, caption)) in root.split_evenly((1, 3)).iter().zip(views) {
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .caption(caption, ("sans-serif", 16))
                .x_label_area_size(32)
                .y_label_area_size(44)
                .build_cartesian_2d(view.lo[a]..view.hi[a], view.lo[b]..view.hi[b])?;
            chart
                .configure_mesh()
                .x_desc(xl)
                .y_desc(yl)
                .light_line_style(WHITE)
                .draw()?;
            let boxes = run.scene.objects.iter().map(|o| o.shape.bounding_box());
            chart.draw_series(boxes.map(|bb| {
                let clip = |v: f64, k: usize| v.clamp(view.lo[k], view.hi[k]);
                Rectangle::new(
                    [
                        (clip(bb.lo[a], a), clip(bb.lo[b], b)),
                        (clip(bb.hi[a], a), clip(bb.hi[b], b)),
                    ],
                    RGBColor(120, 120, 120).mix(0.3).filled(),
                )
            }))?;
            chart.draw_series(
                s.points
                    .iter()
                    .map(|p| Circle::new((p.p[a], p.p[b]), 1, colour(p.w).filled())),
            )?;
        }
        root.present()?;
    }
    let image = image::RgbImage::from_raw(w, h, buf).context("image buffer")?;
    image.save_with_format(file, image::ImageFormat::Png)?;
    Ok(())
}

/// Hands the point clouds and scene boxes to `pbt-logger-points` (next to this binary), which
/// writes them with the rerun SDK: `save:FILE.rrd` or `spawn`.
pub fn to_rerun(target: &str, runs: &[Run]) -> Result<()> {
    let sink_args: Vec<String> = match target.split_once(':') {
        Some(("save", file)) if !file.is_empty() => vec!["--save".into(), file.into()],
        None if target == "spawn" => vec!["--spawn".into()],
        _ => bail!("--rerun {target:?}: give `save:FILE.rrd` or `spawn`"),
    };
    let exe = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(|d| d.join("pbt-logger-points")))
        .filter(|p| p.is_file())
        .context("pbt-logger-points is not next to pbt (build the workspace: cargo build)")?;
    let mut scenes = serde_json::Map::new();
    for r in runs {
        let boxes: Vec<_> = r
            .scene
            .objects
            .iter()
            .map(|o| {
                let b = o.shape.bounding_box();
                json!({"name": o.name, "lo": [b.lo.x, b.lo.y, b.lo.z], "hi": [b.hi.x, b.hi.y, b.hi.z]})
            })
            .collect();
        scenes.insert(r.stats.scene.clone(), json!(boxes));
    }
    let clouds: Vec<_> = runs
        .iter()
        .map(|r| {
            let points: Vec<[f64; 3]> = r.stats.points.iter().map(|p| p.p).collect();
            let rgb: Vec<[u8; 3]> = r
                .stats
                .points
                .iter()
                .map(|p| {
                    let c = colour(p.w);
                    [c.0, c.1, c.2]
                })
                .collect();
            json!({"scene": r.stats.scene, "mode": r.stats.mode, "points": points, "rgb": rgb})
        })
        .collect();
    let doc = json!({"scenes": scenes, "clouds": clouds});
    let mut child = Command::new(&exe)
        .args(&sink_args)
        .stdin(Stdio::piped())
        .spawn()
        .with_context(|| format!("start {}", exe.display()))?;
    {
        let mut stdin = child.stdin.take().context("pbt-logger-points stdin")?;
        serde_json::to_writer(&mut stdin, &doc)?;
        stdin.flush()?;
    }
    let status = child.wait()?;
    if !status.success() {
        bail!("pbt-logger-points failed ({status})");
    }
    Ok(())
}
