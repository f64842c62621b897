//! The simulated world in the recording: the scene's movable objects follow the world's state
//! (each is drawn once, static, where the scene put it, under `world/objects/<name>`, and moved
//! by a `Transform3D` at the 3D rate while it moves, buffered into one chunk per flush), and the
//! contacts are red points with their pair and
//! depth under `world/contacts`.

use crate::columns::{index_of, Rigid, RowTime, TransformSeries};
use crate::error::LogError;
use pbt_msgs::WorldState;
use rerun::RecordingStream;

/// Entity of the contact points.
pub const CONTACTS: &str = "world/contacts";

/// Entity of a movable object (its shape is static below it; its translation follows it).
pub fn object(name: &str) -> String {
    format!("world/objects/{}", crate::scene::entity_name(name))
}

/// How far an object moves before its transform is logged again `[m]`.
const MOVE_M: f64 = 1e-4;

/// One movable object's transform rows, buffered until the recorder's flush.
#[derive(Debug)]
struct ObjectTrack {
    name: String,
    series: TransformSeries,
    logged: [f64; 3],
    held: bool,
    logged_ns: i64,
    /// The newest pose seen since the last row, when it was not logged (not due yet).
    pending: Option<(RowTime, [f64; 3])>,
}

impl ObjectTrack {
    fn log(&mut self, t: RowTime, offset: [f64; 3], held: bool) {
        self.series.push(
            t,
            Rigid {
                translation: offset.map(|v| v as f32),
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
        );
        self.logged = offset;
        self.held = held;
        self.logged_ns = t.stamp_ns;
        self.pending = None;
    }
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|j| (a[j] - b[j]).powi(2)).sum::<f64>().sqrt()
}

/// What of the world was logged last, so that only changes are logged.
#[derive(Debug)]
pub struct WorldView {
    objects: Vec<ObjectTrack>,
    contacts: Vec<(String, i64)>,
    period_ns: i64,
    rows: u64,
}

impl WorldView {
    /// The world's 3D at most every `period_ns` of sample time per object (the 3D rate; a grasp
    /// or a release is logged at once, and the newest pose of a moving object at the next due
    /// state, so the last pose is always there).
    pub fn new(period_ns: i64) -> Self {
        Self {
            objects: Vec::new(),
            contacts: Vec::new(),
            period_ns: period_ns.max(0),
            rows: 0,
        }
    }

    /// Rows logged so far (flushed or buffered).
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Hands the buffered object transforms to rerun, each object's newest pose included (so
    /// that a recording, and a viewer at every flush, ends where the object is).
    pub fn flush(&mut self, rec: &RecordingStream) -> Result<(), LogError> {
        for o in &mut self.objects {
            if let Some((t, offset)) = o.pending.take() {
                if distance(&offset, &o.logged) > MOVE_M {
                    let held = o.held;
                    o.log(t, offset, held);
                    self.rows += 1;
                }
            }
            o.series.flush(rec)?;
        }
        Ok(())
    }

    /// Logs what changed in `w` at `t`.
    pub fn log(
        &mut self,
        rec: &RecordingStream,
        t: RowTime,
        w: &WorldState,
    ) -> Result<(), LogError> {
        for o in w.objects() {
            let name = o.name.as_str();
            let held = o.held == 1;
            let i = match self.objects.iter().position(|k| k.name == name) {
                Some(i) => i,
                None => {
                    self.objects.push(ObjectTrack {
                        name: name.to_string(),
                        series: TransformSeries::new(object(name)),
                        logged: [f64::NAN; 3],
                        held,
                        logged_ns: i64::MIN,
                        pending: None,
                    });
                    self.objects.len() - 1
                }
            };
            let k = &mut self.objects[i];
            let d = distance(&o.offset_m, &k.logged);
            let first = k.logged_ns == i64::MIN;
            let due = t.stamp_ns.saturating_sub(k.logged_ns) >= self.period_ns;
            if first || k.held != held || (due && d > MOVE_M) {
                k.log(t, o.offset_m, held);
                self.rows += 1;
            } else {
                k.pending = (d > MOVE_M).then_some((t, o.offset_m));
            }
        }
        // Contacts: logged when the pairs change or a depth changes by a millimetre.
        let mm = |d: f64| (d * 1e3).round() as i64;
        let same = w.contacts().len() == self.contacts.len()
            && w.contacts()
                .iter()
                .zip(&self.contacts)
                .all(|(c, (pair, depth))| c.pair.as_str() == pair && mm(c.depth_m) == *depth);
        if !same {
            let now: Vec<(String, i64)> = w
                .contacts()
                .iter()
                .map(|c| (c.pair.as_str().to_string(), mm(c.depth_m)))
                .collect();
            let n = w.contacts().len();
            let points: Vec<[f32; 3]> = w
                .contacts()
                .iter()
                .map(|c| c.point_m.map(|v| v as f32))
                .collect();
            let labels: Vec<String> = w
                .contacts()
                .iter()
                .map(|c| format!("{} ({:.1} mm)", c.pair.as_str(), c.depth_m * 1e3))
                .collect();
            // One row of n points; an empty row clears the previous contacts.
            let columns = rerun::Points3D::new(points)
                .with_labels(labels)
                .with_radii(vec![0.012f32; n])
                .with_colors(vec![rerun::Color::from_rgb(230, 25, 75); n])
                .columns([n])
                .map_err(|e| LogError::rerun(CONTACTS, e))?;
            rec.send_columns(CONTACTS, index_of(t), columns)
                .map_err(|e| LogError::rerun(CONTACTS, e))?;
            self.contacts = now;
            self.rows += 1;
        }
        Ok(())
    }
}
