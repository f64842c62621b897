//! The simulated world in the recording: the scene's movable objects follow the world's state
//! (each is drawn once, static, where the scene put it, under `world/objects/<name>`, and moved
//! by a `Transform3D` whenever it moves), and the contacts are red points with their pair and
//! depth under `world/contacts`.

use crate::columns::{index_of, RowTime};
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

/// What of the world was logged last, so that only changes are logged.
#[derive(Debug, Default)]
pub struct WorldView {
    offsets: Vec<(String, [f64; 3], bool)>,
    contacts: Vec<(String, i64)>,
    rows: u64,
}

impl WorldView {
    /// Rows logged so far.
    pub fn rows(&self) -> u64 {
        self.rows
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
            let moved = match self.offsets.iter_mut().find(|(n, ..)| n == name) {
                Some((_, last, was_held)) => {
                    let d = (0..3)
                        .map(|i| (o.offset_m[i] - last[i]).powi(2))
                        .sum::<f64>();
                    let changed = d.sqrt() > MOVE_M || *was_held != held;
                    if changed {
                        *last = o.offset_m;
                        *was_held = held;
                    }
                    changed
                }
                None => {
                    self.offsets.push((name.to_string(), o.offset_m, held));
                    true
                }
            };
            if moved {
                let path = object(name);
                let [x, y, z] = o.offset_m;
                let columns = rerun::Transform3D::from_translation([x as f32, y as f32, z as f32])
                    .columns_of_unit_batches()
                    .map_err(|e| LogError::rerun(&path, e))?;
                rec.send_columns(path.as_str(), index_of(t), columns)
                    .map_err(|e| LogError::rerun(&path, e))?;
                self.rows += 1;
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
