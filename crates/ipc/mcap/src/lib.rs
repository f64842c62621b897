//! pbt messages in [MCAP](https://mcap.dev) files, the format of `pbt record` and `pbt replay`.
//!
//! - One **schema** per message type: its name is the versioned type name
//!   (`pbt::ModuleState.v1`), its encoding [`SCHEMA_ENCODING`], its data a JSON description of
//!   the layout — size, alignment, byte order and every field's name, Rust type, offset and
//!   size ([`schema_json`]).
//! - One **channel** per topic, named as in `pbt topics` (`module/2/state`), with the message
//!   encoding [`MESSAGE_ENCODING`]: each message is the sample's bytes as they lay in shared
//!   memory (`#[repr(C)]`, little-endian, no padding), so a replay sends them back bit for bit.
//! - Per message: `sequence` is the sample's header sequence (low 32 bits; the full 64 are in
//!   the bytes), `publish_time` its header stamp, `log_time` when the recorder took it (both
//!   `CLOCK_MONOTONIC` ns, or the simulated clock of a lockstep run).
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use pbt_mcap::{McapWriter, Recording};
//! use pbt_msgs::{Header, ModuleState};
//! let path = std::env::temp_dir().join(format!("doc-{}.mcap", std::process::id()));
//! let mut w = McapWriter::create(&path, "demo")?;
//! let ch = w.channel::<ModuleState>("module/1/state")?;
//! let s = ModuleState { header: Header { sequence: 7, stamp_ns: 1_000 }, theta_rad: 0.5, ..Default::default() };
//! w.write(ch, &s, 1_200)?;
//! w.finish()?;
//! let rec = Recording::open(&path)?;
//! let m = rec.samples().next().unwrap()?;
//! assert_eq!((m.topic.as_str(), m.sequence, m.publish_time_ns), ("module/1/state", 7, 1_000));
//! assert_eq!(m.decode::<ModuleState>()?.theta_rad, 0.5);
//! # std::fs::remove_file(&path)?; Ok(()) }
//! ```
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use pbt_msgs::{from_plain_bytes, plain_bytes, visit_type, Message, TypeVisitor};
use serde_json::{json, Value};

/// Schema encoding of every pbt schema: the JSON layout description of [`schema_json`].
pub const SCHEMA_ENCODING: &str = "pbt-layout-json";
/// Message encoding of every pbt channel: the `#[repr(C)]` bytes, little-endian.
pub const MESSAGE_ENCODING: &str = "pbt-repr-c";
/// The MCAP profile of pbt recordings.
pub const PROFILE: &str = "pbt";

/// Why reading or writing a recording failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McapError {
    /// The file could not be created, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP layer refused (a damaged or truncated file, a full channel table).
    #[error("{}: {source}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// A message's bytes do not fit its type (another encoding, size or type).
    #[error("topic {topic}: {why}")]
    Layout {
        /// The topic.
        topic: String,
        /// What did not fit.
        why: String,
    },
}

/// The layout description stored as a schema's data.
pub fn schema_json<T: Message>() -> Value {
    let fields: Vec<Value> = T::fields()
        .iter()
        .map(|f| json!({ "name": f.name, "type": f.ty, "offset": f.offset, "size": f.size }))
        .collect();
    json!({
        "type_name": T::TYPE_NAME,
        "size": size_of::<T>(),
        "align": align_of::<T>(),
        "byte_order": "little",
        "header": [
            { "name": "sequence", "type": "u64", "offset": 0, "size": 8 },
            { "name": "stamp_ns", "type": "u64", "offset": 8, "size": 8 },
        ],
        "fields": fields,
    })
}

/// How a writer compresses its chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// zstd: the smallest files (the default).
    #[default]
    Zstd,
    /// lz4: faster, larger.
    Lz4,
    /// None: the samples' bytes as they are.
    None,
}

/// A channel of a [`McapWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelId(u16);

/// What a finished recording holds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriteSummary {
    /// Messages written.
    pub messages: u64,
    /// Bytes of message payload written (before compression).
    pub payload_bytes: u64,
    /// The file's size `[bytes]`.
    pub file_bytes: u64,
}

/// Writes pbt samples into an MCAP file (zstd-compressed chunks, indexed, with a summary).
pub struct McapWriter {
    path: PathBuf,
    inner: mcap::Writer<BufWriter<File>>,
    schemas: BTreeMap<&'static str, u16>,
    types: BTreeMap<u16, &'static str>,
    summary: WriteSummary,
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("path", &self.path)
            .field("summary", &self.summary)
            .finish_non_exhaustive()
    }
}

impl McapWriter {
    /// Creates (or replaces) `path`; `arm` goes into the file's `pbt` metadata record.
    pub fn create(path: &Path, arm: &str) -> Result<McapWriter, McapError> {
        Self::create_with(path, arm, Compression::default())
    }

    /// [`McapWriter::create`] with another compression.
    pub fn create_with(
        path: &Path,
        arm: &str,
        compression: Compression,
    ) -> Result<McapWriter, McapError> {
        let file = File::create(path).map_err(|source| McapError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let fmt = |source| McapError::Format {
            path: path.to_path_buf(),
            source,
        };
        let compression = match compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        };
        let mut inner = mcap::WriteOptions::new()
            .compression(compression)
            .profile(PROFILE)
            .library(concat!("pbt-mcap ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(fmt)?;
        let metadata = mcap::records::Metadata {
            name: "pbt".into(),
            metadata: BTreeMap::from([
                ("arm".to_string(), arm.to_string()),
                ("message_encoding".to_string(), MESSAGE_ENCODING.to_string()),
            ]),
        };
        inner.write_metadata(&metadata).map_err(fmt)?;
        Ok(McapWriter {
            path: path.to_path_buf(),
            inner,
            schemas: BTreeMap::new(),
            types: BTreeMap::new(),
            summary: WriteSummary::default(),
        })
    }

    fn fmt_err(&self, source: mcap::McapError) -> McapError {
        McapError::Format {
            path: self.path.clone(),
            source,
        }
    }

    /// The channel of `topic` carrying `T` (its schema added on first use).
    pub fn channel<T: Message>(&mut self, topic: &str) -> Result<ChannelId, McapError> {
        if plain_bytes(&T::default()).is_none() {
            return Err(McapError::Layout {
                topic: topic.to_string(),
                why: format!("{} is not a padding-free pbt message", T::TYPE_NAME),
            });
        }
        let schema = match self.schemas.get(T::TYPE_NAME) {
            Some(&id) => id,
            None => {
                let data = schema_json::<T>().to_string();
                let id = self
                    .inner
                    .add_schema(T::TYPE_NAME, SCHEMA_ENCODING, data.as_bytes())
                    .map_err(|e| self.fmt_err(e))?;
                self.schemas.insert(T::TYPE_NAME, id);
                id
            }
        };
        let metadata = BTreeMap::from([("type".to_string(), T::TYPE_NAME.to_string())]);
        let id = self
            .inner
            .add_channel(schema, topic, MESSAGE_ENCODING, &metadata)
            .map_err(|e| self.fmt_err(e))?;
        self.types.insert(id, T::TYPE_NAME);
        Ok(ChannelId(id))
    }

    /// The channel of `topic` carrying the message type named `type_name` (for a writer that
    /// learns the types at run time); an error for a type this build does not know.
    pub fn channel_for(&mut self, topic: &str, type_name: &str) -> Result<ChannelId, McapError> {
        struct Add<'a> {
            writer: &'a mut McapWriter,
            topic: &'a str,
        }
        impl TypeVisitor for Add<'_> {
            type Output = Result<ChannelId, McapError>;
            fn visit<T: Message>(self) -> Self::Output {
                self.writer.channel::<T>(self.topic)
            }
        }
        visit_type(
            type_name,
            Add {
                writer: self,
                topic,
            },
        )
        .unwrap_or_else(|| {
            Err(McapError::Layout {
                topic: topic.to_string(),
                why: format!("{type_name} is not a message type of this build"),
            })
        })
    }

    /// Writes one sample given as its bytes ([`pbt_msgs::plain_bytes`]), taken at
    /// `log_time_ns`; the sequence and stamp are read from its header.
    pub fn write_bytes(
        &mut self,
        channel: ChannelId,
        bytes: &[u8],
        log_time_ns: u64,
    ) -> Result<(), McapError> {
        let size = self
            .types
            .get(&channel.0)
            .and_then(|t| pbt_msgs::layout_of(t))
            .map(|l| l.size);
        if size != Some(bytes.len()) {
            return Err(McapError::Layout {
                topic: format!("channel {}", channel.0),
                why: format!("{} bytes for a message of {size:?} bytes", bytes.len()),
            });
        }
        let h = pbt_msgs::Header::from_bytes(bytes).unwrap_or_default();
        self.put(channel, bytes, h.sequence, h.stamp_ns, log_time_ns)
    }

    fn put(
        &mut self,
        channel: ChannelId,
        bytes: &[u8],
        sequence: u64,
        stamp_ns: u64,
        log_time_ns: u64,
    ) -> Result<(), McapError> {
        let header = mcap::records::MessageHeader {
            channel_id: channel.0,
            sequence: sequence as u32,
            log_time: log_time_ns,
            publish_time: stamp_ns,
        };
        self.inner
            .write_to_known_channel(&header, bytes)
            .map_err(|e| self.fmt_err(e))?;
        self.summary.messages += 1;
        self.summary.payload_bytes += bytes.len() as u64;
        Ok(())
    }

    /// Writes one sample taken at `log_time_ns`.
    pub fn write<T: Message>(
        &mut self,
        channel: ChannelId,
        value: &T,
        log_time_ns: u64,
    ) -> Result<(), McapError> {
        if self.types.get(&channel.0) != Some(&T::TYPE_NAME) {
            return Err(McapError::Layout {
                topic: format!("channel {}", channel.0),
                why: format!("it does not carry {}", T::TYPE_NAME),
            });
        }
        let Some(bytes) = plain_bytes(value) else {
            unreachable!("checked when the channel was added");
        };
        let h = *value.header();
        self.put(channel, bytes, h.sequence, h.stamp_ns, log_time_ns)
    }

    /// Messages and payload bytes written so far.
    pub fn summary(&self) -> &WriteSummary {
        &self.summary
    }

    /// Writes the summary and index and closes the file: only a finished file is complete.
    pub fn finish(mut self) -> Result<WriteSummary, McapError> {
        self.inner.finish().map_err(|e| self.fmt_err(e))?;
        drop(self.inner);
        let mut summary = self.summary;
        summary.file_bytes = std::fs::metadata(&self.path)
            .map_err(|source| McapError::Io {
                path: self.path.clone(),
                source,
            })?
            .len();
        Ok(summary)
    }
}

/// One recorded sample.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedSample<'a> {
    /// The topic, relative to the arm (`module/2/state`).
    pub topic: String,
    /// The schema's name: the versioned type name.
    pub type_name: String,
    /// The sample's bytes.
    pub data: std::borrow::Cow<'a, [u8]>,
    /// The header sequence (low 32 bits).
    pub sequence: u32,
    /// When the recorder took it `[ns]`.
    pub log_time_ns: u64,
    /// The sample's header stamp `[ns]`.
    pub publish_time_ns: u64,
}

impl RecordedSample<'_> {
    /// The sample as `T`; an error when it is of another type or size.
    pub fn decode<T: Message>(&self) -> Result<T, McapError> {
        if self.type_name != T::TYPE_NAME {
            return Err(McapError::Layout {
                topic: self.topic.clone(),
                why: format!("it carries {}, not {}", self.type_name, T::TYPE_NAME),
            });
        }
        from_plain_bytes(&self.data).ok_or_else(|| McapError::Layout {
            topic: self.topic.clone(),
            why: format!(
                "{} bytes for {} ({} bytes)",
                self.data.len(),
                T::TYPE_NAME,
                size_of::<T>()
            ),
        })
    }
}

/// Per topic: what a recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSummary {
    /// The topic.
    pub topic: String,
    /// Its type name.
    pub type_name: String,
    /// Messages.
    pub messages: u64,
    /// First and last log time `[ns]`.
    pub first_ns: u64,
    /// Last log time `[ns]`.
    pub last_ns: u64,
    /// Payload bytes.
    pub bytes: u64,
    /// Samples missing by the header sequence (gaps within one publisher run).
    pub gaps: u64,
}

impl TopicSummary {
    /// Mean rate over the topic's own span `[Hz]` (0 with fewer than two messages).
    pub fn rate_hz(&self) -> f64 {
        let span = self.last_ns.saturating_sub(self.first_ns) as f64 * 1e-9;
        if self.messages < 2 || span <= 0.0 {
            0.0
        } else {
            (self.messages - 1) as f64 / span
        }
    }
}

/// A recording read into memory.
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("bytes", &self.bytes.len())
            .finish()
    }
}

impl Recording {
    /// Reads `path`.
    pub fn open(path: &Path) -> Result<Recording, McapError> {
        let bytes = std::fs::read(path).map_err(|source| McapError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Recording {
            path: path.to_path_buf(),
            bytes,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every sample in file order (the recorder writes in log-time order); an error for a
    /// message that is not a pbt one.
    pub fn samples(&self) -> impl Iterator<Item = Result<RecordedSample<'_>, McapError>> + '_ {
        let format = |source| McapError::Format {
            path: self.path.clone(),
            source,
        };
        let (stream, opened) = match mcap::MessageStream::new(&self.bytes) {
            Ok(s) => (Some(s), None),
            Err(e) => (None, Some(Err(format(e)))),
        };
        // After the first error (a damaged file) the stream ends.
        let mut failed = false;
        let messages = stream.into_iter().flatten().map_while(move |m| {
            if failed {
                return None;
            }
            Some(m.map_err(|e| {
                failed = true;
                format(e)
            }))
        });
        opened
            .into_iter()
            .chain(messages.map(|m| m.and_then(sample)))
    }

    /// Topics, counts, spans, bytes and sequence gaps.
    pub fn summary(&self) -> Result<Vec<TopicSummary>, McapError> {
        let mut by_topic: BTreeMap<String, (TopicSummary, Option<u32>)> = BTreeMap::new();
        for s in self.samples() {
            let s = s?;
            let e = by_topic.entry(s.topic.clone()).or_insert_with(|| {
                (
                    TopicSummary {
                        topic: s.topic.clone(),
                        type_name: s.type_name.clone(),
                        messages: 0,
                        first_ns: s.log_time_ns,
                        last_ns: s.log_time_ns,
                        bytes: 0,
                        gaps: 0,
                    },
                    None,
                )
            });
            let (t, last_seq) = e;
            t.messages += 1;
            t.first_ns = t.first_ns.min(s.log_time_ns);
            t.last_ns = t.last_ns.max(s.log_time_ns);
            t.bytes += s.data.len() as u64;
            if let Some(prev) = *last_seq {
                // A restarted publisher counts from 1 again: not a gap.
                if s.sequence > prev.wrapping_add(1) {
                    t.gaps += u64::from(s.sequence - prev - 1);
                }
            }
            *last_seq = Some(s.sequence);
        }
        Ok(by_topic.into_values().map(|(t, _)| t).collect())
    }
}

fn sample(m: mcap::Message<'_>) -> Result<RecordedSample<'_>, McapError> {
    let topic = m.channel.topic.clone();
    if m.channel.message_encoding != MESSAGE_ENCODING {
        return Err(McapError::Layout {
            topic,
            why: format!(
                "message encoding {:?}, not {MESSAGE_ENCODING:?}",
                m.channel.message_encoding
            ),
        });
    }
    let type_name = m
        .channel
        .schema
        .as_ref()
        .map(|s| s.name.clone())
        .unwrap_or_default();
    Ok(RecordedSample {
        topic,
        type_name,
        data: m.data,
        sequence: m.sequence,
        log_time_ns: m.log_time,
        publish_time_ns: m.publish_time,
    })
}
