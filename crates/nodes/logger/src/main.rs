//! `pbt-logger`: records one arm's topics into a `.rrd` file and/or a rerun viewer.
//!
//! ```text
//! pbt-logger --config configs/two_module_arm.toml --namespace demo --save run.rrd
//! pbt-logger --config C --namespace NS --spawn            # start a viewer and stream to it
//! pbt-logger --config C --namespace NS --connect [URL]    # stream to a running viewer
//! ```
//! Runs until SIGINT/SIGTERM (or `--duration`), then prints a summary and where the recording is.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use pbt_logger::geometry::GeometryOptions;
use pbt_logger::run::{run, LoggerOptions, Summary};
use pbt_logger::sink::{Sinks, Viewer, DEFAULT_VIEWER_URL};

/// Records a pbt arm (3D, time series, events) with rerun.
#[derive(Debug, Parser)]
#[command(name = "pbt-logger", version)]
struct Args {
    /// The arm config (TOML), the same file the other processes read.
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    namespace: pbt_ipc::NamespaceArgs,
    /// Write the recording to this `.rrd` file (may be combined with --spawn or --connect).
    #[arg(long, value_name = "FILE")]
    save: Option<PathBuf>,
    /// Start a rerun viewer (`rerun` on PATH, needs a display) and stream to it.
    #[arg(long, conflicts_with = "connect")]
    spawn: bool,
    /// Stream to a running rerun viewer.
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_VIEWER_URL)]
    connect: Option<String>,
    /// Write the .rrd without its footer (the manifest of every chunk, written when the logger
    /// stops; `rerun rrd verify` requires it, readers use it for random access). Until the stop,
    /// rerun keeps ~2 kB per chunk for it (one chunk per entity and flush, whatever the sample
    /// rate); without it the file still reads by a full scan, and `rerun rrd optimize` adds one.
    #[arg(long)]
    no_footer: bool,
    /// The footer is written by default; accepted so that older command lines keep working.
    #[arg(long, hide = true, conflicts_with = "no_footer")]
    footer: bool,
    /// 3D frames per second of sample time.
    #[arg(long, default_value_t = 50.0)]
    geometry_hz: f64,
    /// Seconds of end-effector trail.
    #[arg(long, default_value_t = 2.0)]
    trail_s: f64,
    /// Hand rows to rerun every this many ms [default: 100 with a viewer, 2000 for a file].
    #[arg(long)]
    flush_ms: Option<u64>,
    /// With a file alone: hand the slow series (3D, health, temperatures) to rerun every this
    /// many ms (with a viewer they go at every flush).
    #[arg(long, default_value_t = 5000)]
    slow_flush_ms: u64,
    /// Capacity of the queue between the receiving and the writing thread (samples).
    #[arg(long, default_value_t = 65_536)]
    queue: usize,
    /// Period of the receiving loop in µs (each poll drains every subscriber's buffer).
    #[arg(long, default_value_t = 2000)]
    poll_us: u64,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// iceoryx2 node name (and heartbeat name).
    #[arg(long, default_value = "logger")]
    name: String,
    /// rerun recording id (a viewer merges recordings with the same id).
    #[arg(long)]
    recording_id: Option<String>,
    /// Draw this scene's obstacles (a reference name or a scene file) instead of the config's
    /// `scene`.
    #[arg(long)]
    scene: Option<String>,
    /// Print the summary as one JSON line too.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    match main_inner() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-logger: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn main_inner() -> anyhow::Result<()> {
    let args = Args::parse();
    let spec = pbt_model::load(&args.config)
        .with_context(|| format!("reading the arm config {}", args.config.display()))?;
    let mut spec = spec;
    if let Some(scene) = &args.scene {
        spec.scene = Some(scene.clone());
    }
    let namespace = args.namespace.resolve(Some(&spec.name))?;
    let namespace_name = namespace.arm().to_string();
    let viewer = match (&args.connect, args.spawn) {
        // The launcher passes `--connect ""` when no URL is configured: the default address.
        (Some(url), _) if url.trim().is_empty() => {
            Some(Viewer::Connect(DEFAULT_VIEWER_URL.to_string()))
        }
        (Some(url), _) => Some(Viewer::Connect(url.clone())),
        (None, true) => Some(Viewer::Spawn),
        (None, false) => None,
    };
    if args.save.is_none() && viewer.is_none() {
        anyhow::bail!("say where the recording goes: --save run.rrd, --spawn or --connect [URL]");
    }
    let sinks = Sinks {
        save: args.save.clone(),
        viewer,
        footer: args.footer || !args.no_footer,
    };
    let mut opts = LoggerOptions::new(spec, namespace, sinks);
    opts.node_name = args.name.clone();
    opts.geometry = GeometryOptions {
        rate_hz: args.geometry_hz,
        trail_s: args.trail_s,
        ..GeometryOptions::default()
    };
    opts.flush = args.flush_ms.map(Duration::from_millis);
    opts.slow_flush = Duration::from_millis(args.slow_flush_ms);
    opts.queue = args.queue;
    opts.poll = Duration::from_micros(args.poll_us.max(1));
    opts.duration = match args.duration {
        Some(s) if s.is_finite() && s >= 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--duration {s}: give a number of seconds ≥ 0"),
        None => None,
    };
    opts.recording_id = args.recording_id.clone();
    let arm_name = opts.spec.name.clone();
    let ns = namespace_name.clone();
    let summary = run(&opts, |opened, topics| {
        for line in &opened.lines {
            println!("pbt-logger: {line}");
        }
        println!(
            "pbt-logger: arm {arm_name} (namespace {ns}): subscribed to {topics} topics, ready"
        );
    })?;
    print_summary(&summary, args.json);
    Ok(())
}

fn print_summary(s: &Summary, json: bool) {
    let st = &s.stats;
    let secs = s.elapsed.as_secs_f64().max(1e-9);
    let ms = |ns: u64| ns as f64 / 1e6;
    println!(
        "pbt-logger: {} samples in {:.1} s ({:.0}/s), {} dropped (queue full), {} missed upstream, {} restarts seen, {} 3D frames",
        st.ingested_total(),
        secs,
        st.ingested_total() as f64 / secs,
        s.dropped,
        st.missed_total(),
        st.restarts,
        st.geometry_frames
    );
    println!(
        "pbt-logger: lag sample→writer p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; sample→rerun (per flush) p50 {:.0} ms, max {:.0} ms; receiving loop missed {} cycles",
        ms(st.ingest_lag.quantile(0.5)),
        ms(st.ingest_lag.quantile(0.99)),
        ms(st.ingest_lag.max()),
        ms(st.flush_lag.quantile(0.5)),
        ms(st.flush_lag.max()),
        s.loop_missed
    );
    if let Some(e) = &s.flush_error {
        println!("pbt-logger: warning: the last flush failed: {e}");
    }
    let joint_samples = 2 * st.ingested[0];
    if let (Some(path), Some(bytes)) = (&s.opened.file, s.file_bytes) {
        let per = if joint_samples > 0 {
            format!(
                ", {:.1} B per joint-sample",
                bytes as f64 / joint_samples as f64
            )
        } else {
            String::new()
        };
        println!(
            "pbt-logger: recording {} ({:.2} MB{per}); open it with: rerun {}",
            path.display(),
            bytes as f64 / 1e6,
            path.display()
        );
    }
    if json {
        let v = serde_json::json!({
            "summary": {
                "ingested": st.ingested,
                "missed": st.missed,
                "dropped": s.dropped,
                "received": s.received,
                "restarts": st.restarts,
                "geometry_frames": st.geometry_frames,
                "elapsed_s": secs,
                "ingest_lag_ns": {"p50": st.ingest_lag.quantile(0.5), "p99": st.ingest_lag.quantile(0.99), "max": st.ingest_lag.max(), "mean": st.ingest_lag.mean()},
                "flush_lag_ns": {"p50": st.flush_lag.quantile(0.5), "max": st.flush_lag.max()},
                "loop_missed_cycles": s.loop_missed,
                "file": s.opened.file.as_ref().map(|p| p.display().to_string()),
                "file_bytes": s.file_bytes,
                "joint_samples": joint_samples,
                "rows": st.rows,
            }
        });
        println!("{v}");
    }
}
