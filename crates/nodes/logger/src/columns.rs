//! Column buffers: rows collect here and go to rerun as one chunk per entity and flush
//! (`send_columns`), which is what keeps a 1 kHz series near 30 bytes per row in the file.

use rerun::{
    Capsules3D, RecordingStream, Scalars, SeriesLines, StateChange, TextLog, TimeColumn,
    Transform3D,
};

use crate::error::LogError;

/// Name of the timeline with the samples' own monotonic time stamps (`Header::stamp_ns`).
pub const TIMELINE_STAMP: &str = "stamp";
/// Name of the timeline with the samples' own sequence numbers (`Header::sequence`).
pub const TIMELINE_SEQ: &str = "seq";

/// Where a row sits on the two timelines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct RowTime {
    /// Monotonic time stamp of the sample `[ns]` (`CLOCK_MONOTONIC`, as published).
    pub stamp_ns: i64,
    /// Sequence number of the sample (per publisher).
    pub seq: i64,
}

impl RowTime {
    /// The time of a message header (`u64` saturated into `i64`).
    pub fn of(h: &pbt_msgs::Header) -> Self {
        Self {
            stamp_ns: i64::try_from(h.stamp_ns).unwrap_or(i64::MAX),
            seq: i64::try_from(h.sequence).unwrap_or(i64::MAX),
        }
    }
}

/// The index columns of a buffer: `stamp`, and `seq` unless left out.
#[derive(Debug, Default)]
struct Index {
    stamps: Vec<i64>,
    seqs: Vec<i64>,
    without_seq: bool,
}

impl Index {
    fn push(&mut self, t: RowTime) {
        self.stamps.push(t.stamp_ns);
        if !self.without_seq {
            self.seqs.push(t.seq);
        }
    }

    fn len(&self) -> usize {
        self.stamps.len()
    }

    fn take(&mut self) -> Vec<TimeColumn> {
        let stamps = std::mem::take(&mut self.stamps);
        let mut columns = vec![TimeColumn::new_duration_nanos(TIMELINE_STAMP, stamps)];
        if !self.without_seq {
            let seqs = std::mem::take(&mut self.seqs);
            columns.push(TimeColumn::new_sequence(TIMELINE_SEQ, seqs));
        }
        columns
    }
}

/// How a series decides which samples become rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rate {
    /// Every sample is a row.
    Full,
    /// A sample is a row only when its values differ from the previous row's (lossless for the
    /// latest-at reading rerun does; for slow signals: temperatures, flags, limits).
    OnChange,
}

/// A `Scalars` series of fixed width (one plot line per instance).
#[derive(Debug)]
pub struct ScalarSeries {
    path: String,
    names: Vec<String>,
    rate: Rate,
    step: bool,
    width: usize,
    index: Index,
    values: Vec<f64>,
    last: Vec<f64>,
    declared: bool,
    rows: u64,
}

impl ScalarSeries {
    /// A series at `path`, one line per name (the width follows the first row when `names` is
    /// empty). `step` draws it as a step function (for counters and codes).
    pub fn new(path: impl Into<String>, names: &[&str], rate: Rate, step: bool) -> Self {
        Self {
            path: path.into(),
            names: names.iter().map(|s| s.to_string()).collect(),
            rate,
            step,
            width: names.len(),
            index: Index::default(),
            values: Vec::new(),
            last: Vec::new(),
            declared: false,
            rows: 0,
        }
    }

    /// Replaces the line names (takes effect at the next declaration, i.e. a width change).
    pub fn set_names(&mut self, names: Vec<String>) {
        if names != self.names {
            self.names = names;
            self.declared = false;
        }
    }

    /// The entity path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Rows handed to rerun so far plus the ones buffered.
    pub fn rows(&self) -> u64 {
        self.rows + self.index.len() as u64
    }

    /// Adds a row (or nothing, for an unchanged [`Rate::OnChange`] series). A width different
    /// from the buffered rows' flushes them first.
    pub fn push(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        values: &[f64],
    ) -> Result<(), LogError> {
        if self.rate == Rate::OnChange && self.last.as_slice() == values {
            return Ok(());
        }
        if values.len() != self.width || !self.declared {
            self.flush(rec)?;
            self.width = values.len();
            self.declare(rec)?;
        }
        self.index.push(t);
        self.values.extend_from_slice(values);
        self.last.clear();
        self.last.extend_from_slice(values);
        Ok(())
    }

    fn declare(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        let mut lines = SeriesLines::new();
        if self.names.len() == self.width && self.width > 0 {
            lines = lines.with_names(self.names.iter().map(String::as_str));
        }
        if self.step {
            lines = lines.with_interpolation_mode(rerun::components::InterpolationMode::StepAfter);
        }
        rec.log_static(self.path.as_str(), &lines)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.declared = true;
        Ok(())
    }

    /// Hands the buffered rows to rerun as one chunk.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        let n = self.index.len();
        if n == 0 {
            return Ok(());
        }
        let values = std::mem::take(&mut self.values);
        let columns = Scalars::new(values)
            .columns(std::iter::repeat_n(self.width, n))
            .map_err(|e| LogError::rerun(&self.path, e))?;
        rec.send_columns(self.path.as_str(), self.index.take(), columns)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.rows += n as u64;
        Ok(())
    }
}

/// A `StateChange` series (a lane in rerun's state timeline view): one row per change.
#[derive(Debug)]
pub struct StateSeries {
    path: String,
    index: Index,
    states: Vec<String>,
    last: Option<String>,
    rows: u64,
}

impl StateSeries {
    /// A state lane at `path`.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            index: Index::default(),
            states: Vec::new(),
            last: None,
            rows: 0,
        }
    }

    /// Rows so far (flushed or buffered).
    pub fn rows(&self) -> u64 {
        self.rows + self.index.len() as u64
    }

    /// Records `state` at `t` when it differs from the previous one.
    pub fn push(&mut self, t: RowTime, state: &str) {
        if self.last.as_deref() == Some(state) {
            return;
        }
        self.index.push(t);
        self.states.push(state.to_string());
        self.last = Some(state.to_string());
    }

    /// Hands the buffered rows to rerun.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        let n = self.index.len();
        if n == 0 {
            return Ok(());
        }
        let states = std::mem::take(&mut self.states);
        let columns = StateChange::new()
            .with_state(states)
            .columns_of_unit_batches()
            .map_err(|e| LogError::rerun(&self.path, e))?;
        rec.send_columns(self.path.as_str(), self.index.take(), columns)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.rows += n as u64;
        Ok(())
    }
}

/// Severity of a text row, as rerun's `TextLogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Informational.
    Info,
    /// Needs attention.
    Warn,
    /// Motion stopped or unsafe.
    Critical,
}

impl Level {
    fn as_str(self) -> &'static str {
        match self {
            Level::Info => rerun::components::TextLogLevel::INFO,
            Level::Warn => rerun::components::TextLogLevel::WARN,
            Level::Critical => rerun::components::TextLogLevel::CRITICAL,
        }
    }
}

/// A `TextLog` series: every row is kept.
#[derive(Debug)]
pub struct TextSeries {
    path: String,
    index: Index,
    texts: Vec<String>,
    levels: Vec<&'static str>,
    rows: u64,
}

impl TextSeries {
    /// A text log at `path`.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            index: Index::default(),
            texts: Vec::new(),
            levels: Vec::new(),
            rows: 0,
        }
    }

    /// Rows so far (flushed or buffered).
    pub fn rows(&self) -> u64 {
        self.rows + self.index.len() as u64
    }

    /// Adds a line.
    pub fn push(&mut self, t: RowTime, level: Level, text: String) {
        self.index.push(t);
        self.texts.push(text);
        self.levels.push(level.as_str());
    }

    /// Hands the buffered rows to rerun.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        let n = self.index.len();
        if n == 0 {
            return Ok(());
        }
        let texts = std::mem::take(&mut self.texts);
        let levels = std::mem::take(&mut self.levels);
        let columns = TextLog::update_fields()
            .with_many_text(texts)
            .with_many_level(levels)
            .columns_of_unit_batches()
            .map_err(|e| LogError::rerun(&self.path, e))?;
        rec.send_columns(self.path.as_str(), self.index.take(), columns)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.rows += n as u64;
        Ok(())
    }
}

/// A rigid transform in rerun's single precision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Translation `[m]`.
    pub translation: [f32; 3],
    /// Rotation as a unit quaternion `(x, y, z, w)`.
    pub rotation_xyzw: [f32; 4],
}

impl Rigid {
    /// True when every translation and quaternion component differs by at most `tol`.
    pub fn close_to(&self, other: &Rigid, tol: f32) -> bool {
        let t = self
            .translation
            .iter()
            .zip(&other.translation)
            .all(|(a, b)| (a - b).abs() <= tol);
        let r = self
            .rotation_xyzw
            .iter()
            .zip(&other.rotation_xyzw)
            .all(|(a, b)| (a - b).abs() <= tol);
        t && r
    }
}

/// A `Transform3D` series of one entity (its pose relative to its parent entity), on change.
#[derive(Debug)]
pub struct TransformSeries {
    path: String,
    index: Index,
    translations: Vec<[f32; 3]>,
    rotations: Vec<rerun::Quaternion>,
    last: Option<Rigid>,
    rows: u64,
}

impl TransformSeries {
    /// Transforms of the entity at `path`.
    pub fn new(path: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            index: Index::default(),
            translations: Vec::new(),
            rotations: Vec::new(),
            last: None,
            rows: 0,
        }
    }

    /// The entity path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Rows so far (flushed or buffered).
    pub fn rows(&self) -> u64 {
        self.rows + self.index.len() as u64
    }

    /// Records the pose at `t` unless it equals the previous one to 10⁻⁷ (then latest-at
    /// already gives it; frames fixed to their parent only differ by rounding).
    pub fn push(&mut self, t: RowTime, pose: Rigid) {
        if self.last.is_some_and(|l| l.close_to(&pose, 1e-7)) {
            return;
        }
        self.index.push(t);
        self.translations.push(pose.translation);
        self.rotations
            .push(rerun::Quaternion::from_xyzw(pose.rotation_xyzw));
        self.last = Some(pose);
    }

    /// Forgets the previous pose, so that the next push is always a row (after a `Clear`).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Hands the buffered rows to rerun.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        let n = self.index.len();
        if n == 0 {
            return Ok(());
        }
        let translations = std::mem::take(&mut self.translations);
        let rotations = std::mem::take(&mut self.rotations);
        let columns = Transform3D::update_fields()
            .with_many_translation(translations)
            .with_many_quaternion(rotations)
            .columns_of_unit_batches()
            .map_err(|e| LogError::rerun(&self.path, e))?;
        rec.send_columns(self.path.as_str(), self.index.take(), columns)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.rows += n as u64;
        Ok(())
    }
}

/// Logs one row of a capsule (length along the entity's +z, from its origin) at `t`;
/// `t = None` logs it as static.
pub fn log_capsule(
    rec: &RecordingStream,
    path: &str,
    t: Option<RowTime>,
    length_m: f32,
    radius_m: f32,
    color: [u8; 3],
) -> Result<(), LogError> {
    let capsule = Capsules3D::from_lengths_and_radii([length_m], [radius_m])
        .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])]);
    match t {
        None => rec.log_static(path, &capsule),
        Some(t) => {
            let columns = capsule
                .columns_of_unit_batches()
                .map_err(|e| LogError::rerun(path, e))?;
            rec.send_columns(path, index_of(t), columns)
        }
    }
    .map_err(|e| LogError::rerun(path, e))
}

/// Clears the entity at `path` (not its children) from `t` on: it disappears from the 3D view.
pub fn log_clear(rec: &RecordingStream, path: &str, t: RowTime) -> Result<(), LogError> {
    let columns = rerun::Clear::flat()
        .columns_of_unit_batches()
        .map_err(|e| LogError::rerun(path, e))?;
    rec.send_columns(path, index_of(t), columns)
        .map_err(|e| LogError::rerun(path, e))
}

/// The index columns of a single row.
pub fn index_of(t: RowTime) -> Vec<TimeColumn> {
    index_of_rows(&[t])
}

/// The index columns of several rows.
pub fn index_of_rows(times: &[RowTime]) -> Vec<TimeColumn> {
    let mut i = Index::default();
    for &t in times {
        i.push(t);
    }
    i.take()
}

/// How a [`RecordSeries`] field stores its values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// `Float64`: the measured joint positions, which read back exactly as published.
    F64,
    /// `Float32`: rates, currents, setpoints, torques: 7 digits plot them, in half the bytes.
    F32,
}

#[derive(Debug)]
struct Field {
    name: String,
    precision: Precision,
    width: usize,
    values: Vec<f64>,
}

/// The component a [`RecordSeries`] field is stored as: `ARCHETYPE:FIELD`.
pub fn record_component(archetype: &str, field: &str) -> String {
    format!("{archetype}:{field}")
}

/// Every full-rate scalar of one message on one entity, one row per sample. The fields share
/// the row (its row id and both time stamps, which cost more than two values when every field
/// is an entity of its own); each is a component `ARCHETYPE:FIELD` (a rerun `DynamicArchetype`)
/// with one plot line per value, and the blueprint points each plot at one of them.
#[derive(Debug)]
pub struct RecordSeries {
    path: String,
    archetype: &'static str,
    fields: Vec<Field>,
    index: Index,
    rows: u64,
}

impl RecordSeries {
    /// A series at `path` of the message type `archetype` (e.g. `pbt.ModuleState`) with these
    /// fields; their widths follow the first row.
    pub fn new(
        path: impl Into<String>,
        archetype: &'static str,
        fields: &[(&str, Precision)],
    ) -> Self {
        Self {
            path: path.into(),
            archetype,
            fields: fields
                .iter()
                .map(|&(name, precision)| Field {
                    name: name.to_string(),
                    precision,
                    width: 0,
                    values: Vec::new(),
                })
                .collect(),
            index: Index::default(),
            rows: 0,
        }
    }

    /// Leaves the `seq` timeline out: for records derived from other topics, whose own
    /// publisher's sequence numbers mean nothing next to the states' (they stay on `stamp`).
    pub fn without_seq(mut self) -> Self {
        self.index.without_seq = true;
        self
    }

    /// The entity path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Rows handed to rerun so far plus the ones buffered.
    pub fn rows(&self) -> u64 {
        self.rows + self.index.len() as u64
    }

    /// Adds a row: one slice per field, in the order of [`RecordSeries::new`]. A width
    /// different from the buffered rows' flushes them first.
    pub fn push(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        values: &[&[f64]],
    ) -> Result<(), LogError> {
        debug_assert_eq!(values.len(), self.fields.len(), "{}", self.path);
        let changed = self
            .fields
            .iter()
            .zip(values)
            .any(|(f, v)| f.width != v.len());
        if changed {
            self.flush(rec)?;
            for (f, v) in self.fields.iter_mut().zip(values) {
                f.width = v.len();
            }
        }
        self.index.push(t);
        for (f, v) in self.fields.iter_mut().zip(values) {
            f.values.extend_from_slice(v);
        }
        Ok(())
    }

    /// Hands the buffered rows to rerun as one chunk.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        use rerun::external::arrow::array::{ArrayRef, Float32Array, Float64Array};
        use rerun::AsComponents as _;
        let n = self.index.len();
        if n == 0 {
            return Ok(());
        }
        let mut columns = Vec::with_capacity(self.fields.len());
        for f in &mut self.fields {
            let values = std::mem::take(&mut f.values);
            let array: ArrayRef = match f.precision {
                Precision::F64 => std::sync::Arc::new(Float64Array::from(values)),
                Precision::F32 => {
                    std::sync::Arc::new(values.iter().map(|&v| v as f32).collect::<Float32Array>())
                }
            };
            let field = rerun::ComponentIdentifier::try_new(&f.name)
                .map_err(|e| LogError::rerun(&self.path, e))?;
            let batches = rerun::DynamicArchetype::new(self.archetype)
                .with_component_from_data(field, array)
                .as_serialized_batches();
            for b in batches {
                columns.push(
                    b.partitioned(std::iter::repeat_n(f.width, n))
                        .map_err(|e| LogError::rerun(&self.path, e))?,
                );
            }
        }
        rec.send_columns(self.path.as_str(), self.index.take(), columns)
            .map_err(|e| LogError::rerun(&self.path, e))?;
        self.rows += n as u64;
        Ok(())
    }
}
