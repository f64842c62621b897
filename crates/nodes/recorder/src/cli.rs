//! The command lines of `pbt record` / `pbt-recorder` and `pbt replay`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context};
use pbt_ipc::NamespaceArgs;
use pbt_mcap::Recording;

use crate::replay::NOT_REPLAYED;
use crate::{Rate, RecordOptions, ReplayOptions, TopicFilter};

/// `pbt record`: every topic of an arm into an MCAP file, or `--info` on one.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (replaced if it exists).
    #[arg(long, short = 'o', required_unless_present = "info")]
    pub output: Option<PathBuf>,
    /// Print what a recording holds (topics, types, counts, rates, duration, bytes) instead.
    #[arg(long, value_name = "FILE", conflicts_with = "output")]
    pub info: Option<PathBuf>,
    /// Only these topics (shell globs on the name relative to the arm: `module/*/state`).
    #[arg(long, num_args = 1.., value_name = "GLOB")]
    pub topics: Vec<String>,
    /// Leave these topics out (globs).
    #[arg(long, num_args = 1.., value_name = "GLOB")]
    pub exclude: Vec<String>,
    /// Stop after this many seconds. By default, record until SIGINT/SIGTERM.
    #[arg(long, value_parser = pbt_ipc::args::seconds)]
    pub duration: Option<Duration>,
    /// Take part in the arm's lockstep run as its last stage (the world must expect a
    /// participant named `recorder`; `pbt launch --lockstep --record-ipc` does this).
    #[arg(long)]
    pub lockstep: bool,
    /// Drain every subscriber this often [ms] (the buffers hold 32 samples).
    #[arg(long, default_value_t = 5)]
    pub poll_ms: u64,
    /// Chunk compression.
    #[arg(long, value_enum, default_value = "zstd")]
    pub compression: CompressionArg,
    /// Poll under `SCHED_FIFO` at this priority (0: no).
    #[arg(long, default_value_t = 0)]
    pub rt_priority: u8,
    /// Arm config: its name gives the namespace when `--namespace` is not given.
    #[arg(long, short = 'c', env = "PBT_CONFIG")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub namespace: NamespaceArgs,
    /// Print the end report (or `--info`) as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `--compression`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CompressionArg {
    /// The smallest files.
    Zstd,
    /// Faster, larger.
    Lz4,
    /// None.
    None,
}

/// `pbt replay`: a recording published back into an arm's namespace.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The MCAP file (`pbt record`).
    pub input: PathBuf,
    /// Speed: a factor of the recorded speed, or `max` (as fast as possible).
    #[arg(long, default_value = "1.0", value_parser = parse_rate)]
    pub rate: Rate,
    /// Only these topics (globs). By default, every topic but `heartbeat` and `lockstep/*`.
    #[arg(long, num_args = 1.., value_name = "GLOB")]
    pub topics: Vec<String>,
    /// Start again at the end, until SIGINT/SIGTERM.
    #[arg(long = "loop")]
    pub looped: bool,
    /// Re-run the pure nodes: start the kinematics and dynamics processes on a lockstep
    /// recording's inputs (in a namespace of their own unless `--namespace` is given), with
    /// the replay as their clock, and compare their outputs with the recorded ones bit for
    /// bit; exits 1 on a difference.
    #[arg(long, conflicts_with_all = ["rate", "topics", "looped"])]
    pub rerun: bool,
    /// Arm config (for `--rerun`: the arm of the recording). Its name gives the namespace when
    /// `--namespace` is not given.
    #[arg(long, short = 'c', env = "PBT_CONFIG")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub namespace: NamespaceArgs,
    /// Print the end report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// A `--rate` value.
pub fn parse_rate(text: &str) -> Result<Rate, String> {
    if text == "max" {
        return Ok(Rate::Max);
    }
    match text.parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 && r <= 1e6 => Ok(Rate::Times(r)),
        _ => Err(format!(
            "{text:?}: give a speed factor above 0 (1.0 = as recorded) or `max`"
        )),
    }
}

/// `pbt record` / `pbt-recorder`.
pub fn record(args: &RecordArgs, out: &mut dyn Write) -> anyhow::Result<ExitCode> {
    if let Some(path) = &args.info {
        return info(path, args.json, out);
    }
    let ns = args.namespace.resolve_with_config(args.config.as_deref())?;
    let Some(output) = &args.output else {
        bail!("give -o FILE");
    };
    let mut opts = RecordOptions::new(output);
    opts.filter = TopicFilter::new(&args.topics, &args.exclude)?;
    opts.duration = args.duration;
    opts.lockstep = args.lockstep;
    opts.rt_priority = args.rt_priority;
    opts.poll = Duration::from_millis(args.poll_ms.clamp(1, 30));
    opts.compression = match args.compression {
        CompressionArg::Zstd => pbt_mcap::Compression::Zstd,
        CompressionArg::Lz4 => pbt_mcap::Compression::Lz4,
        CompressionArg::None => pbt_mcap::Compression::None,
    };
    if let Some(config) = &args.config {
        let spec = pbt_model::load(config)?;
        opts.upfront = crate::arm_topics(&ns, &spec);
    }
    pbt_ipc::say!(
        "pbt record: arm {} → {}{}",
        ns.arm(),
        output.display(),
        if args.lockstep { " (lockstep)" } else { "" }
    );
    let report = crate::record(&ns, &opts, &mut |line| pbt_ipc::say!("pbt record: {line}"))
        .with_context(|| format!("recording arm {} into {}", ns.arm(), output.display()))?;
    if args.json {
        let topics: Vec<serde_json::Value> = report
            .topics
            .iter()
            .map(|t| {
                serde_json::json!({"topic": t.topic, "type": t.type_name, "recorded": t.recorded,
                    "missed": t.missed, "dropped": t.dropped})
            })
            .collect();
        let v = serde_json::json!({
            "file": output, "seconds": report.seconds, "messages": report.file.messages,
            "file_bytes": report.file.file_bytes, "payload_bytes": report.file.payload_bytes,
            "bytes_per_sample": report.bytes_per_sample(), "lost": report.lost(), "topics": topics,
        });
        writeln!(out, "{v}")?;
    } else {
        writeln!(out, "{}", report.table())?;
    }
    Ok(ExitCode::SUCCESS)
}

fn info(path: &std::path::Path, json: bool, out: &mut dyn Write) -> anyhow::Result<ExitCode> {
    let rec = Recording::open(path)?;
    let topics = rec.summary()?;
    let first = topics.iter().map(|t| t.first_ns).min().unwrap_or(0);
    let last = topics.iter().map(|t| t.last_ns).max().unwrap_or(0);
    let duration = last.saturating_sub(first) as f64 * 1e-9;
    let messages: u64 = topics.iter().map(|t| t.messages).sum();
    let bytes = std::fs::metadata(path)?.len();
    if json {
        let list: Vec<serde_json::Value> = topics
            .iter()
            .map(|t| {
                serde_json::json!({"topic": t.topic, "type": t.type_name, "messages": t.messages,
                    "rate_hz": t.rate_hz(), "bytes": t.bytes, "gaps": t.gaps,
                    "first_ns": t.first_ns, "last_ns": t.last_ns})
            })
            .collect();
        let v = serde_json::json!({"file": path, "duration_s": duration, "messages": messages,
            "file_bytes": bytes, "topics": list});
        writeln!(out, "{v}")?;
        return Ok(ExitCode::SUCCESS);
    }
    let w = topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    writeln!(
        out,
        "{}: {messages} messages, {} topics, {duration:.3} s, {bytes} bytes",
        path.display(),
        topics.len()
    )?;
    writeln!(
        out,
        "{:<w$}  {:>9}  {:>10}  {:>6}  {:>11}  TYPE",
        "TOPIC", "MESSAGES", "RATE", "GAPS", "BYTES"
    )?;
    for t in &topics {
        writeln!(
            out,
            "{:<w$}  {:>9}  {:>7.1} Hz  {:>6}  {:>11}  {}",
            t.topic,
            t.messages,
            t.rate_hz(),
            t.gaps,
            t.bytes,
            t.type_name
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `pbt replay` without `--rerun`.
pub fn replay(args: &ReplayArgs, out: &mut dyn Write) -> anyhow::Result<ExitCode> {
    let ns = args.namespace.resolve_with_config(args.config.as_deref())?;
    let mut opts = ReplayOptions::new(&args.input);
    opts.rate = args.rate;
    opts.looped = args.looped;
    let exclude: Vec<String> = if args.topics.is_empty() {
        NOT_REPLAYED.iter().map(|s| s.to_string()).collect()
    } else {
        Vec::new()
    };
    opts.filter = TopicFilter::new(&args.topics, &exclude)?;
    pbt_ipc::say!("pbt replay: {} → arm {}", args.input.display(), ns.arm());
    let r = crate::replay(&ns, &opts, &mut |line| pbt_ipc::say!("pbt replay: {line}"))
        .with_context(|| format!("replaying {}", args.input.display()))?;
    if args.json {
        let v = serde_json::json!({"published": r.published, "total": r.total(), "passes": r.passes,
            "seconds": r.seconds, "recorded_seconds": r.recorded_seconds, "interrupted": r.interrupted});
        writeln!(out, "{v}")?;
    } else {
        writeln!(
            out,
            "replayed {} samples of {} topics in {:.3} s ({} pass{}; recorded span {:.3} s){}",
            r.total(),
            r.published.len(),
            r.seconds,
            r.passes,
            if r.passes == 1 { "" } else { "es" },
            r.recorded_seconds,
            if r.interrupted { ", interrupted" } else { "" }
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Prints a re-run's comparison; the exit code says whether every output came back.
pub fn print_rerun(
    r: &crate::RerunReport,
    json: bool,
    out: &mut dyn Write,
) -> anyhow::Result<ExitCode> {
    if json {
        let topics: Vec<serde_json::Value> = r
            .topics
            .iter()
            .map(|t| {
                serde_json::json!({"topic": t.topic, "recorded": t.recorded, "rerun": t.rerun,
                    "identical": t.identical, "first_difference": t.first_difference})
            })
            .collect();
        let v = serde_json::json!({"ticks": r.ticks, "inputs": r.inputs, "seconds": r.seconds,
            "identical": r.identical(), "topics": topics});
        writeln!(out, "{v}")?;
    } else {
        writeln!(
            out,
            "re-ran {} ticks ({} input samples) in {:.2} s",
            r.ticks, r.inputs, r.seconds
        )?;
        for t in &r.topics {
            writeln!(
                out,
                "  {:<12} {} of {} recorded samples identical bit for bit ({} published){}",
                t.topic,
                t.identical,
                t.recorded,
                t.rerun,
                t.first_difference
                    .as_ref()
                    .map(|d| format!("; first difference: {d}"))
                    .unwrap_or_default()
            )?;
        }
        writeln!(
            out,
            "{}",
            if r.identical() {
                "identical"
            } else {
                "DIFFERENT"
            }
        )?;
    }
    Ok(if r.identical() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
