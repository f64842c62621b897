//! `pbt-logger-points`: writes workspace point clouds (from `pbt workspace --rerun …`, as JSON
//! on stdin) with the rerun SDK: one `Points3D` per scene × mode in the colours it was given (manipulability),
//! the scene's obstacles as `Boxes3D`, all static (an analysis has no time axis).
//!
//! ```text
//! pbt workspace --scene tunnel --rerun save:tunnel.rrd     # runs this with --save tunnel.rrd
//! ```

use anyhow::{bail, Context as _};
use clap::Parser;
use pbt_logger::sink::{self, Sinks, Viewer};
use rerun::RecordingStreamBuilder;
use serde_json::Value;
use std::io::Read;
use std::path::PathBuf;

/// Writes workspace point clouds to an .rrd file or a viewer.
#[derive(Debug, Parser)]
#[command(name = "pbt-logger-points", version)]
struct Args {
    /// Write an .rrd file.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Spawn a viewer and stream to it.
    #[arg(long)]
    spawn: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut text = String::new();
    std::io::stdin().read_to_string(&mut text)?;
    let doc: Value = serde_json::from_str(&text).context("reading the clouds from stdin")?;
    let sinks = Sinks {
        save: args.save.clone(),
        viewer: args.spawn.then_some(Viewer::Spawn),
        footer: true,
    };
    if sinks.save.is_none() && sinks.viewer.is_none() {
        bail!("give --save FILE.rrd or --spawn");
    }
    let builder = RecordingStreamBuilder::new("pbt").recording_name("pbt workspace");
    let (rec, opened) = sink::open(builder, &sinks)?;
    for line in &opened.lines {
        pbt_ipc::say!("pbt-logger-points: {line}");
    }
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    let empty = serde_json::Map::new();
    for (scene, boxes) in doc["scenes"].as_object().unwrap_or(&empty) {
        let boxes = boxes.as_array().map(Vec::as_slice).unwrap_or(&[]);
        let (mut centers, mut halves, mut labels) = (Vec::new(), Vec::new(), Vec::new());
        for b in boxes {
            let lo = vec3(&b["lo"])?;
            let hi = vec3(&b["hi"])?;
            centers.push([0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k])));
            halves.push([0, 1, 2].map(|k| 0.5 * (hi[k] - lo[k])));
            labels.push(b["name"].as_str().unwrap_or("?").to_string());
        }
        let path = format!("world/{scene}/obstacles");
        rec.log_static(
            path.as_str(),
            &rerun::Boxes3D::from_centers_and_half_sizes(centers, halves)
                .with_labels(labels)
                .with_colors([rerun::Color::from_unmultiplied_rgba(120, 120, 120, 90)]),
        )?;
    }
    for cloud in doc["clouds"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
        let scene = cloud["scene"].as_str().unwrap_or("scene");
        let mode = cloud["mode"].as_str().unwrap_or("mode");
        let mut positions = Vec::new();
        for p in cloud["points"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
            let [x, y, z] = vec3(p)?;
            positions.push([x as f32, y as f32, z as f32]);
        }
        let colors: Vec<rerun::Color> = cloud["rgb"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or(&[])
            .iter()
            .map(|c| vec3(c).map(|[r, g, b]| rerun::Color::from_rgb(r as u8, g as u8, b as u8)))
            .collect::<anyhow::Result<_>>()?;
        if colors.len() != positions.len() {
            bail!(
                "{scene}/{mode}: {} points but {} colours",
                positions.len(),
                colors.len()
            );
        }
        let path = format!("world/{scene}/{mode}");
        rec.log_static(
            path.as_str(),
            &rerun::Points3D::new(positions)
                .with_colors(colors)
                .with_radii([0.003]),
        )?;
    }
    rec.flush_blocking()?;
    drop(rec);
    Ok(())
}

fn vec3(v: &Value) -> anyhow::Result<[f64; 3]> {
    let a: Vec<f64> = v
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    match a.as_slice() {
        [x, y, z] => Ok([*x, *y, *z]),
        _ => bail!("expected [x, y, z], got {v}"),
    }
}
