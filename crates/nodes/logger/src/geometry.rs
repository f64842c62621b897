//! The arm in 3D: capsules for every straight piece (`Arm::segments`), the named frames as a
//! transform hierarchy (`Arm::frames`), and the end effector's trail.
//!
//! Geometry that never changes (base motors, host links, tool) is logged once as static data;
//! the scissor rods (P) and half-links (B) are logged when a unit enters the mode that has them
//! and cleared when it leaves it. Per step only transforms are logged, and only those that moved.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use pbt_kinematics::{Arm, FrameName, NamedFrame, Pose, SegmentKind};
use pbt_model::ModeString;
use rerun::RecordingStream;

use crate::columns::{log_capsule, log_clear, Rigid, RowTime, TransformSeries};
use crate::entity;
use crate::error::LogError;

/// Settings of the 3D part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometryOptions {
    /// 3D frames per second of sample time. By default, this is 50.
    pub rate_hz: f64,
    /// Length of the end effector's trail `[s]` of sample time. By default, this is 2.
    pub trail_s: f64,
    /// The trail is re-logged every this many 3D frames. By default, this is 5.
    pub trail_every: u64,
    /// Length of the axes drawn at every frame `[m]`. By default, this is 0.04.
    pub axis_length_m: f32,
}

impl Default for GeometryOptions {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            trail_s: 2.0,
            trail_every: 5,
            axis_length_m: 0.04,
        }
    }
}

#[derive(Debug)]
struct LinkSlot {
    series: TransformSeries,
    fixed: bool,
    active: bool,
    logged: Option<(f32, f32)>,
    color: [u8; 3],
}

/// Decimates module states to 3D frames and logs them.
#[derive(Debug)]
pub struct Geometry {
    arm: Arm,
    opts: GeometryOptions,
    period_ns: i64,
    next_due: Option<i64>,
    links: BTreeMap<String, LinkSlot>,
    frames: BTreeMap<String, TransformSeries>,
    trail: VecDeque<[f32; 3]>,
    trail_cap: usize,
    trail_rows: Vec<(RowTime, Vec<[f32; 3]>)>,
    frames_logged: u64,
    refused: u64,
    last_refusal: Option<String>,
}

impl Geometry {
    /// 3D logging for `arm`.
    pub fn new(arm: Arm, opts: GeometryOptions) -> Self {
        let rate = if opts.rate_hz.is_finite() && opts.rate_hz > 0.0 {
            opts.rate_hz
        } else {
            GeometryOptions::default().rate_hz
        };
        let period_ns = (1e9 / rate).round().max(1.0) as i64;
        let trail_cap = ((opts.trail_s * rate).round().max(2.0) as usize).min(10_000);
        Self {
            arm,
            opts,
            period_ns,
            next_due: None,
            links: BTreeMap::new(),
            frames: BTreeMap::new(),
            trail: VecDeque::with_capacity(trail_cap),
            trail_cap,
            trail_rows: Vec::new(),
            frames_logged: 0,
            refused: 0,
            last_refusal: None,
        }
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Interval between 3D frames in sample time `[ns]`.
    pub fn period_ns(&self) -> i64 {
        self.period_ns
    }

    /// 3D frames logged so far.
    pub fn frames_logged(&self) -> u64 {
        self.frames_logged
    }

    /// Joint vectors the kinematics refused (NaN, wrong length), and the last reason.
    pub fn refused(&self) -> (u64, Option<&str>) {
        (self.refused, self.last_refusal.as_deref())
    }

    /// True when a sample stamped `stamp_ns` should become a 3D frame (decimation by the
    /// samples' time, not the logger's clock).
    pub fn due(&self, stamp_ns: i64) -> bool {
        self.next_due.is_none_or(|due| stamp_ns >= due)
    }

    /// Logs the arm at joint vector `q` (host joints first) and `modes` at time `t`.
    /// Returns `Ok(false)` when the kinematics refused `q` (counted, see [`Geometry::refused`]).
    pub fn emit(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<bool, LogError> {
        self.next_due = Some(match self.next_due {
            Some(due) if due + self.period_ns > t.stamp_ns => due + self.period_ns,
            _ => t.stamp_ns + self.period_ns,
        });
        let (segments, frames) = match (self.arm.segments(q, modes), self.arm.frames(q, modes)) {
            (Ok(s), Ok(f)) => (s, f),
            (Err(e), _) | (_, Err(e)) => {
                self.refused += 1;
                self.last_refusal = Some(e.to_string());
                return Ok(false);
            }
        };
        self.log_links(rec, t, &segments)?;
        self.log_frames(rec, t, &frames)?;
        self.frames_logged += 1;
        Ok(true)
    }

    fn log_links(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        segments: &[pbt_kinematics::Segment],
    ) -> Result<(), LogError> {
        let mut ordinal: BTreeMap<(usize, u8), usize> = BTreeMap::new();
        let mut seen: Vec<String> = Vec::with_capacity(segments.len());
        for seg in segments {
            let n = ordinal.entry((seg.unit, kind_code(seg.kind))).or_insert(0);
            *n += 1;
            let path = entity::link(seg.unit, seg.kind, *n);
            let d = seg.b - seg.a;
            let length = d.norm() as f32;
            let radius = seg.radius as f32;
            let slot = self.links.entry(path.clone()).or_insert_with(|| LinkSlot {
                series: TransformSeries::new(path.clone()),
                fixed: matches!(
                    seg.kind,
                    SegmentKind::Motor | SegmentKind::HostLink | SegmentKind::Tool
                ),
                active: false,
                logged: None,
                color: color(seg.kind),
            });
            let changed = slot
                .logged
                .is_none_or(|(l, r)| (l - length).abs() > 1e-6 || (r - radius).abs() > 1e-7);
            if slot.fixed {
                if slot.logged.is_none() {
                    log_capsule(rec, &path, None, length, radius, slot.color)?;
                    slot.logged = Some((length, radius));
                }
            } else if !slot.active || changed {
                log_capsule(rec, &path, Some(t), length, radius, slot.color)?;
                slot.logged = Some((length, radius));
                slot.series.reset();
            }
            slot.active = true;
            slot.series.push(
                t,
                Rigid {
                    translation: f32s(&seg.a),
                    rotation_xyzw: quat_xyzw(&z_to(&d)),
                },
            );
            seen.push(path);
        }
        for (path, slot) in &mut self.links {
            if slot.active && !seen.contains(path) {
                slot.active = false;
                slot.series.flush(rec)?;
                slot.series.reset();
                if !slot.fixed {
                    slot.logged = None;
                }
                log_clear(rec, path, t)?;
            }
        }
        Ok(())
    }

    fn log_frames(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        frames: &[NamedFrame],
    ) -> Result<(), LogError> {
        let mut parent_path = entity::FRAMES_ROOT.to_string();
        let mut parent_pose = Pose::identity();
        for f in frames {
            if matches!(f.name, FrameName::HingePos | FrameName::HingeNeg) {
                continue;
            }
            let path = format!("{parent_path}/{}", entity::frame_name(f));
            let series = match self.frames.get_mut(&path) {
                Some(s) => s,
                None => {
                    rec.log_static(
                        path.as_str(),
                        &rerun::TransformAxes3D::new(self.opts.axis_length_m),
                    )
                    .map_err(|e| LogError::rerun(&path, e))?;
                    self.frames
                        .entry(path.clone())
                        .or_insert_with(|| TransformSeries::new(path.clone()))
                }
            };
            let rel_r = parent_pose.r.transpose() * f.pose.r;
            let rel_p = parent_pose.r.transpose() * (f.pose.p - parent_pose.p);
            series.push(
                t,
                Rigid {
                    translation: f32s(&rel_p),
                    rotation_xyzw: quat_xyzw(&rel_r),
                },
            );
            if f.name == FrameName::EndEffector {
                self.push_trail(t, f32s(&f.pose.p));
            }
            parent_path = path;
            parent_pose = f.pose;
        }
        Ok(())
    }

    fn push_trail(&mut self, t: RowTime, p: [f32; 3]) {
        if self.trail.len() == self.trail_cap {
            self.trail.pop_front();
        }
        self.trail.push_back(p);
        if self.frames_logged % self.opts.trail_every.max(1) == 0 && self.trail.len() >= 2 {
            self.trail_rows
                .push((t, self.trail.iter().copied().collect()));
        }
    }

    fn flush_trail(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        if self.trail_rows.is_empty() {
            return Ok(());
        }
        let rows = std::mem::take(&mut self.trail_rows);
        let n = rows.len();
        let mut times = Vec::with_capacity(n);
        let mut strips = Vec::with_capacity(n);
        for (t, strip) in rows {
            times.push(t);
            strips.push(strip);
        }
        let columns = rerun::LineStrips3D::new(strips)
            .with_radii(std::iter::repeat_n(0.002f32, n))
            .with_colors(std::iter::repeat_n(rerun::Color::from_rgb(220, 60, 160), n))
            .columns_of_unit_batches()
            .map_err(|e| LogError::rerun(entity::EE_TRAIL, e))?;
        rec.send_columns(
            entity::EE_TRAIL,
            crate::columns::index_of_rows(&times),
            columns,
        )
        .map_err(|e| LogError::rerun(entity::EE_TRAIL, e))
    }

    /// Hands every buffered transform to rerun.
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        for slot in self.links.values_mut() {
            slot.series.flush(rec)?;
        }
        for s in self.frames.values_mut() {
            s.flush(rec)?;
        }
        self.flush_trail(rec)
    }

    /// Transform rows per entity path (flushed or buffered), for statistics and tests.
    pub fn rows(&self) -> BTreeMap<String, u64> {
        let links = self.links.iter().map(|(p, s)| (p.clone(), s.series.rows()));
        let frames = self.frames.iter().map(|(p, s)| (p.clone(), s.rows()));
        links.chain(frames).collect()
    }
}

fn kind_code(k: SegmentKind) -> u8 {
    match k {
        SegmentKind::Motor => 0,
        SegmentKind::HalfLink => 1,
        SegmentKind::Rod => 2,
        SegmentKind::Tool => 3,
        SegmentKind::HostLink => 4,
    }
}

fn color(k: SegmentKind) -> [u8; 3] {
    match k {
        SegmentKind::Motor => [80, 80, 95],
        SegmentKind::HalfLink => [60, 120, 220],
        SegmentKind::Rod => [235, 140, 40],
        SegmentKind::Tool => [60, 180, 90],
        SegmentKind::HostLink => [175, 175, 175],
    }
}

fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// A rotation taking +z to the direction of `d` (identity for a zero vector).
fn z_to(d: &Vector3<f64>) -> Matrix3<f64> {
    let z = Vector3::z();
    match UnitQuaternion::rotation_between(&z, d) {
        Some(q) => q.to_rotation_matrix().into_inner(),
        // Antiparallel (or zero): half a turn about x maps +z to −z.
        None if d.z < 0.0 => {
            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI).into_inner()
        }
        None => Matrix3::identity(),
    }
}

fn quat_xyzw(r: &Matrix3<f64>) -> [f32; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    let c = q.coords; // (i, j, k, w)
    [c.x as f32, c.y as f32, c.z as f32, c.w as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotate(q: [f32; 4], v: Vector3<f64>) -> Vector3<f64> {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            f64::from(q[3]),
            f64::from(q[0]),
            f64::from(q[1]),
            f64::from(q[2]),
        ));
        q * v
    }

    #[test]
    fn capsule_rotation_points_z_along_the_segment() {
        for d in [
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, -2.0),
            Vector3::new(1.0, 2.0, -0.5),
            Vector3::new(-0.3, 0.0, 0.0),
        ] {
            let q = quat_xyzw(&z_to(&d));
            let z = rotate(q, Vector3::z());
            assert!((z - d.normalize()).norm() < 1e-6, "{d:?} -> {z:?}");
        }
    }

    #[test]
    fn decimation_follows_sample_time() {
        let arm = Arm::new(&pbt_model::ArmSpec::demo_two_units());
        let g = Geometry::new(arm, GeometryOptions::default());
        assert!(g.due(0));
        assert_eq!(g.period_ns, 20_000_000);
    }
}

/// Collects a trajectory's segments and turns the complete trajectory into the end-effector path
/// it plans, sampled with the planner's own quintics and the arm's FK.
#[derive(Debug)]
pub struct PlannedPaths {
    arm: Arm,
    pending: std::collections::BTreeMap<u64, Vec<pbt_msgs::TrajectorySegment>>,
}

impl PlannedPaths {
    /// For `arm`.
    pub fn new(arm: Arm) -> Self {
        PlannedPaths {
            arm,
            pending: std::collections::BTreeMap::new(),
        }
    }

    /// Takes one segment; once its trajectory is complete, the tool's path and the mode
    /// switches on it (where, and e.g. `unit 2 P→B`).
    pub fn add(&mut self, seg: &pbt_msgs::TrajectorySegment) -> Option<PlannedPath> {
        let list = self.pending.entry(seg.trajectory_id).or_default();
        list.push(*seg);
        if (list.len() as u32) < seg.segment_count {
            return None;
        }
        let mut segs = self.pending.remove(&seg.trajectory_id)?;
        segs.sort_by_key(|s| s.segment_index);
        // Old incomplete trajectories (a lost segment) must not pile up.
        self.pending.retain(|id, _| *id > seg.trajectory_id);
        let n_units = self.arm.spec().n_units();
        let mut points = Vec::new();
        let mut switches = Vec::new();
        let mut previous: Option<pbt_model::ModeString> = None;
        for s in &segs {
            let n = usize::from(s.n_joints).min(pbt_msgs::MAX_JOINTS);
            let Ok(modes) = pbt_model::ModeString::from_bits(s.modes, n_units) else {
                continue;
            };
            if let Some(before) = previous.filter(|b| *b != modes) {
                if let Ok(p) = self.arm.ee(&s.q_start[..n], &modes) {
                    let units: Vec<String> = (0..n_units)
                        .filter(|&i| before.get(i) != modes.get(i))
                        .map(|i| {
                            let (a, b) = (before.modes()[i].letter(), modes.modes()[i].letter());
                            format!("unit {} {a}→{b}", i + 1)
                        })
                        .collect();
                    switches.push(([p.x as f32, p.y as f32, p.z as f32], units.join(", ")));
                }
            }
            previous = Some(modes);
            let dur = s.duration_ns as f64 * 1e-9;
            let motion = pbt_planning::JointQuintics::new(
                [&s.q_start[..n], &s.qd_start[..n], &s.qdd_start[..n]],
                [&s.q_end[..n], &s.qd_end[..n], &s.qdd_end[..n]],
                dur,
            );
            let steps = 40;
            for k in 0..=steps {
                let t = dur * f64::from(k) / f64::from(steps);
                let q = motion.eval(t).0;
                if let Ok(p) = self.arm.ee(&q, &modes) {
                    points.push([p.x as f32, p.y as f32, p.z as f32]);
                }
            }
        }
        (points.len() >= 2).then_some(PlannedPath { points, switches })
    }
}

/// A planned trajectory as the logger draws it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPath {
    /// The tool's path, sampled along every segment.
    pub points: Vec<[f32; 3]>,
    /// Each mode switch: where the tool is, and which units switch which way.
    pub switches: Vec<([f32; 3], String)>,
}

impl Geometry {
    /// Logs the planned end-effector path and its mode switches (replacing the previous
    /// plan's).
    pub fn log_planned_path(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        path: PlannedPath,
    ) -> Result<(), LogError> {
        // One row of n points (an empty row clears the previous plan's switches).
        let (at, labels): (Vec<[f32; 3]>, Vec<String>) = path.switches.into_iter().unzip();
        let n = at.len();
        let columns = rerun::Points3D::new(at)
            .with_labels(labels)
            .with_radii(vec![0.012f32; n])
            .with_colors(vec![rerun::Color::from_rgb(245, 130, 48); n])
            .columns([n])
            .map_err(|e| LogError::rerun(entity::PLANNED_SWITCHES, e))?;
        rec.send_columns(
            entity::PLANNED_SWITCHES,
            crate::columns::index_of(t),
            columns,
        )
        .map_err(|e| LogError::rerun(entity::PLANNED_SWITCHES, e))?;
        let columns = rerun::LineStrips3D::new([path.points])
            .with_radii([0.003f32])
            .with_colors([rerun::Color::from_rgb(60, 180, 75)])
            .columns_of_unit_batches()
            .map_err(|e| LogError::rerun(entity::PLANNED_PATH, e))?;
        rec.send_columns(entity::PLANNED_PATH, crate::columns::index_of(t), columns)
            .map_err(|e| LogError::rerun(entity::PLANNED_PATH, e))
    }
}
