//! `pbt record`: every topic of a namespace into an MCAP file.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use pbt_ipc::introspect::pubsub_topics;
use pbt_ipc::{CycleOptions, Flow, Node, NodeOptions, SeqStatus};
use pbt_mcap::{McapError, McapWriter, WriteSummary};
use pbt_msgs::{monotonic_ns, Namespace};

use pbt_ipc::bytes::BytesIn;

use crate::TopicFilter;

/// What to record and for how long.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The MCAP file (replaced when it exists).
    pub output: PathBuf,
    /// The topics taken. By default, every topic.
    pub filter: TopicFilter,
    /// Stop after this long. By default, this is `None` (until SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// New topics (a process started later) are looked for when a service appears, and at the
    /// latest this often. By default, this is 5 s.
    pub rescan: Duration,
    /// How often every subscriber is drained. By default, this is 5 ms: the subscribers'
    /// buffers (32 samples, `pbt_msgs::qos`) hold 32 ms of a 1 kHz topic, and a poll's cost
    /// per topic is paid 5 times less often than at 1 ms.
    pub poll: Duration,
    /// Samples that may wait for the file writer (a thread of its own, so that compressing a
    /// chunk never stalls the subscribers). By default, this is 65 536.
    pub queue: usize,
    /// The recorder's node name (its heartbeat in `pbt nodes`). By default, this is `recorder`.
    pub node_name: String,
    /// Take part in the namespace's lockstep run as its last stage
    /// (`pbt_msgs::STAGE_RECORDER`): every tick's samples, none missed, logged at the tick's
    /// simulated time. The world must list the recorder's node name among its participants
    /// (`pbt launch --lockstep --record-ipc` does). By default, this is `false`.
    pub lockstep: bool,
    /// Topics subscribed to at once, before any process of the arm may have created them
    /// ([`arm_topics`]): a lossless topic keeps no history, so a topic found only by a later
    /// scan loses what was sent before (a launch's first trajectory). By default, none.
    pub upfront: Vec<(String, String, String)>,
    /// Chunk compression. By default, zstd.
    pub compression: pbt_mcap::Compression,
    /// `SCHED_FIFO` priority for the polling thread (not the writer's): beside a launch's
    /// busy processes on 2 cores, the recorder at normal priority got a third of its polls.
    /// 0: none. By default, this is 0.
    pub rt_priority: u8,
}

impl RecordOptions {
    /// Everything into `output`, until a signal.
    pub fn new(output: impl Into<PathBuf>) -> Self {
        Self {
            output: output.into(),
            filter: TopicFilter::default(),
            duration: None,
            rescan: Duration::from_secs(5),
            poll: Duration::from_millis(5),
            queue: 1 << 16,
            node_name: "recorder".into(),
            lockstep: false,
            rt_priority: 0,
            upfront: Vec::new(),
            compression: pbt_mcap::Compression::Zstd,
        }
    }
}

/// What one topic gave.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicCount {
    /// The topic, relative to the arm.
    pub topic: String,
    /// Its message type.
    pub type_name: String,
    /// Samples written.
    pub recorded: u64,
    /// Samples that never reached the recorder: gaps in a publisher's sequence (a latest-value
    /// buffer overwritten before the recorder drained it, or a full lossless one).
    pub missed: u64,
    /// Samples received but dropped because the writer's queue was full.
    pub dropped: u64,
}

/// The end of a recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordReport {
    /// Per topic, in name order.
    pub topics: Vec<TopicCount>,
    /// What the file holds.
    pub file: WriteSummary,
    /// How long it recorded `[s]`.
    pub seconds: f64,
    /// The recorder's own polling cycles and how many came late.
    pub cycles: u64,
    /// Polling cycles that missed their slot.
    pub missed_cycles: u64,
    /// Longest time one poll took `[ns]`.
    pub longest_poll_ns: u64,
}

impl RecordReport {
    /// Samples missed or dropped over every topic.
    pub fn lost(&self) -> u64 {
        self.topics.iter().map(|t| t.missed + t.dropped).sum()
    }

    /// File bytes per recorded sample.
    pub fn bytes_per_sample(&self) -> f64 {
        self.file.file_bytes as f64 / self.file.messages.max(1) as f64
    }

    /// One line per topic and a total, as `pbt record` prints them.
    pub fn table(&self) -> String {
        let w = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let mut out = format!(
            "{:<w$}  {:>9}  {:>8}  {:>7}  {:>9}  TYPE\n",
            "TOPIC", "RECORDED", "MISSED", "DROPPED", "RATE"
        );
        for t in &self.topics {
            out += &format!(
                "{:<w$}  {:>9}  {:>8}  {:>7}  {:>7.1} Hz  {}\n",
                t.topic,
                t.recorded,
                t.missed,
                t.dropped,
                t.recorded as f64 / self.seconds.max(1e-9),
                t.type_name
            );
        }
        out += &format!(
            "{} polls, {} late, longest {:.2} ms\n",
            self.cycles,
            self.missed_cycles,
            self.longest_poll_ns as f64 * 1e-6
        );
        out += &format!(
            "{} samples in {:.2} s, {} lost; {} bytes ({:.1} B per sample, {:.1} B before compression)",
            self.file.messages,
            self.seconds,
            self.lost(),
            self.file.file_bytes,
            self.bytes_per_sample(),
            self.file.payload_bytes as f64 / self.file.messages.max(1) as f64
        );
        out
    }
}

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The file could not be written.
    #[error(transparent)]
    File(#[from] McapError),
    /// The arm's node could not be created or its topics not listed or read.
    #[error("{0}")]
    Ipc(String),
}

fn ipc(e: impl std::fmt::Display) -> RecordError {
    RecordError::Ipc(e.to_string())
}

enum Item {
    Channel {
        topic: String,
        type_name: String,
    },
    Sample {
        channel: u16,
        log_time_ns: u64,
        bytes: Box<[u8]>,
    },
}

/// Drains one subscribed topic into the writer's queue, counting gaps and drops.
fn drain_into(
    port: &mut dyn BytesIn,
    channel: u16,
    tx: &SyncSender<Item>,
    count: &mut TopicCount,
) -> Result<(), RecordError> {
    port.drain(&mut |bytes, status| {
        if let SeqStatus::Gap { missed } = status {
            count.missed += missed;
        }
        let item = Item::Sample {
            channel,
            log_time_ns: monotonic_ns(),
            bytes: bytes.into(),
        };
        match tx.try_send(item) {
            Ok(()) => count.recorded += 1,
            Err(TrySendError::Full(_)) => count.dropped += 1,
            Err(TrySendError::Disconnected(_)) => return Err("the file writer stopped".into()),
        }
        Ok(())
    })
    .map_err(ipc)
}

/// Finds the topics to record. Listing an arm's services reads every service's config and
/// checks its nodes (hundreds of milliseconds in a debug build), so it runs on a thread of its
/// own, and only when the services' directory changed (or every few seconds, since file times
/// are coarse).
struct Scanner {
    ns: Namespace,
    filter: TopicFilter,
    known: std::collections::BTreeSet<String>,
}

impl Scanner {
    fn new(ns: &Namespace, filter: &TopicFilter) -> Self {
        Self {
            ns: ns.clone(),
            filter: filter.clone(),
            known: Default::default(),
        }
    }

    /// Topics not seen before.
    fn scan(&mut self) -> Result<Vec<(String, String, String)>, pbt_ipc::IntrospectError> {
        let mut new = Vec::new();
        for (topic, service, type_name) in pubsub_topics(&self.ns)? {
            if self.filter.takes(&topic) && self.known.insert(service.clone()) {
                new.push((topic, service, type_name));
            }
        }
        Ok(new)
    }

    fn run(
        mut self,
        stop: &std::sync::atomic::AtomicBool,
        every: Duration,
        found: &std::sync::mpsc::Sender<(String, String, String)>,
    ) {
        let dir = pbt_ipc::introspect::services_dir(&self.ns).ok();
        let stamp = || {
            let m = std::fs::metadata(dir.as_ref()?).ok()?;
            m.modified().ok()
        };
        let mut seen = stamp();
        let mut last = Instant::now();
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(20));
            let stamp = stamp();
            if stamp == seen && last.elapsed() < every {
                continue;
            }
            seen = stamp;
            last = Instant::now();
            for t in self.scan().unwrap_or_default() {
                if found.send(t).is_err() {
                    return;
                }
            }
        }
    }
}

fn write_file(mut w: McapWriter, rx: Receiver<Item>) -> Result<WriteSummary, McapError> {
    let mut channels = Vec::new();
    for item in rx {
        match item {
            Item::Channel { topic, type_name } => channels.push(w.channel_for(&topic, &type_name)?),
            Item::Sample {
                channel,
                log_time_ns,
                bytes,
            } => w.write_bytes(channels[usize::from(channel)], &bytes, log_time_ns)?,
        }
    }
    w.finish()
}

/// Records the topics of `ns` that `opts.filter` takes into `opts.output` until SIGINT/SIGTERM
/// or `opts.duration`; `notice` gets a line per topic taken (and per one refused). The file is
/// complete (summary, index) when this returns, also after a signal.
pub fn record(
    ns: &Namespace,
    opts: &RecordOptions,
    notice: &mut dyn FnMut(&str),
) -> Result<RecordReport, RecordError> {
    let node = Node::with_options(
        ns,
        &opts.node_name,
        NodeOptions {
            handle_signals: true,
            cleanup_dead_nodes: false,
        },
    )
    .map_err(ipc)?;
    let writer = McapWriter::create_with(&opts.output, ns.arm(), opts.compression)?;
    let (tx, rx) = sync_channel(opts.queue.max(1));
    let file = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_file(writer, rx))
        .map_err(ipc)?;
    let mut taps: Vec<(Box<dyn BytesIn>, TopicCount)> = Vec::new();
    let open = |taps: &mut Vec<(Box<dyn BytesIn>, TopicCount)>,
                (topic, service, type_name): (String, String, String),
                notice: &mut dyn FnMut(&str)|
     -> Result<(), RecordError> {
        match pbt_ipc::bytes::subscribe(&node, &service, &type_name) {
            Ok(tap) => {
                let channel = Item::Channel {
                    topic: topic.clone(),
                    type_name: type_name.clone(),
                };
                tx.send(channel)
                    .map_err(|_| ipc("the file writer stopped"))?;
                notice(&format!("recording {topic} ({type_name})"));
                taps.push((
                    tap,
                    TopicCount {
                        topic,
                        type_name,
                        ..TopicCount::default()
                    },
                ));
            }
            Err(why) => notice(&format!("not recording {topic}: {why}")),
        }
        Ok(())
    };
    // In a lockstep run, what arrives before the first turn is logged at tick 0's time (the
    // epoch), so that a re-run sends it before tick 1.
    if opts.lockstep {
        pbt_model::clock::set_lockstep_ns(pbt_ipc::lockstep::EPOCH_NS);
    }
    // Subscribed before the first cycle: in a lockstep run, before the recorder joins and so
    // before the world's first tick (lossless topics keep no history for a late subscriber).
    let mut scanner = Scanner::new(ns, &opts.filter);
    let upfront: Vec<_> = opts
        .upfront
        .iter()
        .filter(|(topic, service, _)| {
            opts.filter.takes(topic) && scanner.known.insert(service.clone())
        })
        .cloned()
        .collect();
    // Opening a subscriber takes milliseconds: the open ones are drained after each, or the
    // first ones' buffers overflow while the last are opened.
    let drain = |taps: &mut Vec<(Box<dyn BytesIn>, TopicCount)>| -> Result<(), RecordError> {
        for (i, (tap, count)) in taps.iter_mut().enumerate() {
            drain_into(tap.as_mut(), i as u16, &tx, count)?;
        }
        Ok(())
    };
    let mut initial: Vec<_> = upfront
        .into_iter()
        .chain(scanner.scan().map_err(ipc)?)
        .collect();
    // In a lockstep run they are opened now, before the recorder joins (nothing runs until
    // then); otherwise in the first cycle, right after the loop's own start-up (its heartbeat
    // service took ~50 ms in a debug build: 52 samples of each topic overflowed meanwhile).
    if opts.lockstep {
        for t in initial.drain(..) {
            open(&mut taps, t, notice)?;
        }
    }
    let (found_tx, found) = std::sync::mpsc::channel();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let scanning = {
        let stop = stop.clone();
        let rescan = opts.rescan;
        std::thread::Builder::new()
            .name("topic-scan".into())
            .spawn(move || scanner.run(&stop, rescan, &found_tx))
            .map_err(ipc)?
    };
    if opts.lockstep {
        node.set_lockstep(pbt_msgs::STAGE_RECORDER);
    }
    if opts.rt_priority > 0 {
        let p = opts.rt_priority;
        match pbt_ipc::realtime::try_fifo(i32::from(p)) {
            Ok(()) => notice(&format!("polling under SCHED_FIFO priority {p}")),
            Err(e) => notice(&format!("SCHED_FIFO refused ({e}); polling without")),
        }
    }
    let start = Instant::now();
    let mut polling = false;
    let result = node.run_cycle(
        &CycleOptions::new(opts.poll),
        |_| -> Result<Flow, RecordError> {
            if !polling {
                for t in initial.drain(..) {
                    open(&mut taps, t, notice)?;
                    drain(&mut taps)?;
                }
                polling = true;
                notice(&format!(
                    "polling {} topics every {:?}",
                    taps.len(),
                    opts.poll
                ));
            }
            while let Ok(t) = found.try_recv() {
                open(&mut taps, t, notice)?;
                drain(&mut taps)?;
            }
            drain(&mut taps)?;
            Ok(match opts.duration {
                Some(d) if start.elapsed() >= d => Flow::Stop,
                _ => Flow::Continue,
            })
        },
    );
    let seconds = start.elapsed().as_secs_f64();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = scanning.join();
    drop(tx);
    let written = file.join().map_err(|_| ipc("the file writer panicked"))?;
    let stats = result.map_err(ipc)?.stats;
    let mut topics: Vec<TopicCount> = taps.into_iter().map(|(_, c)| c).collect();
    topics.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(RecordReport {
        topics,
        file: written?,
        seconds,
        cycles: stats.cycles,
        missed_cycles: stats.missed_cycles,
        longest_poll_ns: stats.exec_max_ns,
    })
}
