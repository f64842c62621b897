//! The logger process: a receiving thread on pbt-ipc, a writer thread on rerun, a bounded
//! queue between them.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver as QueueRx, RecvTimeoutError};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use pbt_ipc::{CycleOptions, Flow, Node};
use pbt_model::ArmSpec;
use pbt_msgs::Namespace;
use rerun::RecordingStreamBuilder;

use crate::error::{LogError, SinkError, SubscribeError};
use crate::geometry::GeometryOptions;
use crate::receiver::{Counters, Receiver, Sample};
use crate::recorder::{Recorder, RecorderOptions, RecorderStats};
use crate::sink::{self, Opened, Sinks};

/// Settings of one logger run.
#[derive(Debug, Clone)]
pub struct LoggerOptions {
    /// The arm.
    pub spec: ArmSpec,
    /// The arm instance's namespace.
    pub namespace: Namespace,
    /// Destinations.
    pub sinks: Sinks,
    /// iceoryx2 node name. By default, this is `logger`.
    pub node_name: String,
    /// 3D settings.
    pub geometry: GeometryOptions,
    /// Interval between hand-overs to rerun. By default, this is 100 ms for a live viewer and
    /// 2 s for a file alone (fewer, larger chunks: smaller files).
    pub flush: Option<Duration>,
    /// Interval between hand-overs of the slow series (3D, health, temperatures) when the
    /// recording goes to a file alone (with a viewer they go at every flush). 5 s by default.
    pub slow_flush: Duration,
    /// Samples the queue between the threads holds; beyond, samples are dropped and counted.
    /// By default, this is 65 536 (about 20 MB).
    pub queue: usize,
    /// Period of the receiving loop. By default, this is 2 ms: each poll drains every buffer, and
    /// the module states keep 256 samples for this reader (`pbt_msgs::qos::STATE_STREAM`, a
    /// 250 ms stall at 1 kHz), the other state topics 32 (30 ms).
    pub poll: Duration,
    /// Stop after this long. By default, this is `None` (until SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// Recording id (rerun merges recordings with the same id in a viewer). By default, rerun
    /// makes a random one.
    pub recording_id: Option<String>,
}

impl LoggerOptions {
    /// Options with the defaults for `spec`, `namespace` and `sinks`.
    pub fn new(spec: ArmSpec, namespace: Namespace, sinks: Sinks) -> Self {
        Self {
            spec,
            namespace,
            sinks,
            node_name: "logger".into(),
            geometry: GeometryOptions::default(),
            flush: None,
            slow_flush: Duration::from_secs(5),
            queue: 65_536,
            poll: Duration::from_millis(2),
            duration: None,
            recording_id: None,
        }
    }
}

/// Why a logger run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The destination could not be opened.
    #[error(transparent)]
    Sink(#[from] SinkError),
    /// Joining the arm failed.
    #[error(transparent)]
    Node(#[from] pbt_ipc::NodeError),
    /// Subscribing failed.
    #[error(transparent)]
    Subscribe(#[from] SubscribeError),
    /// The receiving loop failed.
    #[error(transparent)]
    Loop(#[from] pbt_ipc::RunError),
    /// rerun refused data.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The writer thread panicked.
    #[error("the writer thread panicked")]
    WriterPanicked,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The destinations.
    pub opened: Opened,
    /// The recorder's statistics.
    pub stats: RecorderStats,
    /// Samples taken from iceoryx2.
    pub received: u64,
    /// Samples dropped because the writer fell behind.
    pub dropped: u64,
    /// Duration of the run.
    pub elapsed: Duration,
    /// The receiving loop's missed cycles.
    pub loop_missed: u64,
    /// File size, when saving.
    pub file_bytes: Option<u64>,
    /// Last flush of the rerun sinks failed (e.g. the viewer went away); the message.
    pub flush_error: Option<String>,
}

/// Runs the logger until a signal, `opts.duration` or a writer error. `on_ready` is called once
/// every subscriber exists (the moment publishers can start and be sure to be recorded).
pub fn run(
    opts: &LoggerOptions,
    on_ready: impl FnOnce(&Opened, usize),
) -> Result<Summary, RunError> {
    let started = Instant::now();
    let mut builder = RecordingStreamBuilder::new("pbt")
        .recording_name(format!("{} ({})", opts.spec.name, opts.namespace.arm()))
        .send_properties(true)
        .with_blueprint(crate::blueprint::layout(&opts.spec));
    if let Some(id) = &opts.recording_id {
        builder = builder.recording_id(id.clone());
    }
    let (rec, opened) = sink::open(builder, &opts.sinks)?;
    rec.set_log_time_enabled(false);
    rec.set_log_tick_enabled(false);

    let node = Node::new(&opts.namespace, &opts.node_name)?;
    let counters = Arc::new(Counters::default());
    let mut receiver = Receiver::open(
        &node,
        &opts.namespace,
        opts.spec.n_units(),
        counters.clone(),
    )?;
    let recorder = Recorder::new(
        rec.clone(),
        &opts.spec,
        RecorderOptions {
            geometry: opts.geometry,
            slow_flush: if opts.sinks.is_live() {
                opts.flush.unwrap_or(Duration::from_millis(100))
            } else {
                opts.slow_flush
            },
        },
        counters.clone(),
    )?;
    let flush = opts.flush.unwrap_or(if opts.sinks.is_live() {
        Duration::from_millis(100)
    } else {
        Duration::from_millis(2000)
    });
    let (tx, rx) = mpsc::sync_channel::<Sample>(opts.queue.max(1));
    let writer_failed = Arc::new(AtomicBool::new(false));
    let writer = {
        let failed = writer_failed.clone();
        thread::Builder::new()
            .name("pbt-logger-writer".into())
            .spawn(move || {
                let r = write_loop(recorder, &rx, flush);
                if r.is_err() {
                    failed.store(true, Ordering::Relaxed);
                }
                r
            })
            .map_err(|_| RunError::WriterPanicked)?
    };
    on_ready(&opened, receiver.topics());

    let deadline = opts.duration.map(|d| Instant::now() + d);
    let cycle = CycleOptions::new(opts.poll);
    let result = node.run_cycle(&cycle, |_| {
        receiver.poll(&tx)?;
        let stop = receiver.writer_gone()
            || writer_failed.load(Ordering::Relaxed)
            || deadline.is_some_and(|d| Instant::now() >= d);
        Ok::<_, pbt_ipc::ReceiveError>(if stop { Flow::Stop } else { Flow::Continue })
    });
    // Take what arrived during the last cycle, then let the writer finish.
    let _ = receiver.poll(&tx);
    drop(tx);
    let written = writer.join().map_err(|_| RunError::WriterPanicked)?;
    let summary_loop = result?;
    let stats = written?;
    let flush_error = rec
        .flush_with_timeout(Duration::from_secs(5))
        .err()
        .map(|e| e.to_string());
    // The last handle (the recorder's went with the writer thread): dropping it joins rerun's
    // threads, and the file sink's drop writes the `.rrd` footer (`Sinks::footer`) before the
    // size below is read. An early return drops it the same way.
    drop(rec);
    drop(node);
    let file_bytes = opened
        .file
        .as_ref()
        .and_then(|p: &PathBuf| std::fs::metadata(p).ok())
        .map(|m| m.len());
    Ok(Summary {
        received: counters.received_total(),
        dropped: counters.dropped_total(),
        opened,
        stats,
        elapsed: started.elapsed(),
        loop_missed: summary_loop.stats.missed_cycles,
        file_bytes,
        flush_error,
    })
}

/// The writer thread: ingests samples as they come, flushes every `flush`; returns when the
/// queue's sending side is gone and everything is handed to rerun.
pub fn write_loop(
    mut recorder: Recorder,
    rx: &QueueRx<Sample>,
    flush: Duration,
) -> Result<RecorderStats, LogError> {
    let counters = recorder.counters();
    let mut next_flush = Instant::now() + flush;
    let mut since_flush = 0usize;
    loop {
        let wait = next_flush.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait) {
            Ok(sample) => {
                counters.dequeued.fetch_add(1, Ordering::Relaxed);
                recorder.ingest(sample)?;
                since_flush += 1;
                // Bounded memory even when a flush interval holds a flood.
                if since_flush >= 200_000 {
                    recorder.flush(false)?;
                    since_flush = 0;
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if Instant::now() >= next_flush {
            recorder.flush(false)?;
            since_flush = 0;
            next_flush = Instant::now() + flush;
        }
    }
    recorder.flush(true)?;
    Ok(recorder.stats())
}
