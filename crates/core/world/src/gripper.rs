//! The parallel gripper on the tool flange and the scene's movable objects: a grasp attaches
//! the object the fingers close on, its mass then loads the arm; a release drops it onto the
//! first surface under it.

use nalgebra::Vector3;
use pbt_scene::{Object, Shape};

/// The gripper's ratings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperSpec {
    /// Fully open `[m]`. By default, 0.085.
    pub max_width_m: f64,
    /// Finger speed `[m/s]`. By default, 0.1.
    pub speed_m_s: f64,
    /// Grip force limit `[N]`. By default, 40.
    pub force_n: f64,
    /// How far an object's centre may be from the tool point for the fingers to close on it
    /// `[m]`. By default, 0.03.
    pub reach_m: f64,
}

impl Default for GripperSpec {
    fn default() -> Self {
        Self {
            max_width_m: 0.085,
            speed_m_s: 0.1,
            force_n: 40.0,
            reach_m: 0.03,
        }
    }
}

/// What the gripper does now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    /// Finger opening `[m]`.
    pub width_m: f64,
    /// Where the fingers are going `[m]`.
    pub target_m: f64,
    /// Grip force on a held object `[N]` (0 when empty).
    pub force_n: f64,
    /// The movable object held (index in [`crate::World::movables`]).
    pub held: Option<usize>,
}

/// A movable object of the scene: its shape where the scene put it, and how far it has moved.
#[derive(Debug, Clone, PartialEq)]
pub struct Movable {
    /// Its name in the scene.
    pub name: String,
    /// Its shape as the scene placed it.
    pub shape: Shape,
    /// Mass `[kg]`.
    pub mass_kg: f64,
    /// Displacement from the scene's placement `[m]`.
    pub offset: Vector3<f64>,
    /// The centre relative to the tool point while held `[m]`.
    pub(crate) grip: Option<Vector3<f64>>,
}

impl Movable {
    /// From a scene object with a mass.
    pub fn new(o: &Object) -> Option<Self> {
        Some(Self {
            name: o.name.clone(),
            shape: o.shape.clone(),
            mass_kg: o.mass?,
            offset: Vector3::zeros(),
            grip: None,
        })
    }

    /// Its centre now (the centre of its bounding box, moved) `[m]`.
    pub fn center(&self) -> Vector3<f64> {
        let b = self.shape.bounding_box();
        (b.lo + b.hi) / 2.0 + self.offset
    }

    /// Its bounding box's half height `[m]`.
    pub fn half_height(&self) -> f64 {
        let b = self.shape.bounding_box();
        (b.hi.z - b.lo.z) / 2.0
    }

    /// The opening at which parallel fingers closing horizontally meet it `[m]`.
    pub fn grasp_width(&self) -> f64 {
        match &self.shape {
            Shape::Sphere { radius, .. }
            | Shape::Cylinder { radius, .. }
            | Shape::Capsule { radius, .. } => 2.0 * radius,
            s => {
                let b = s.bounding_box();
                (b.hi.x - b.lo.x).min(b.hi.y - b.lo.y)
            }
        }
    }

    /// True while the gripper holds it.
    pub fn is_held(&self) -> bool {
        self.grip.is_some()
    }
}

/// Where an object released with its centre at `c` comes to rest: on the highest top of the
/// `fixed` objects under it (whose footprint holds `c`'s x, y and whose top is below its centre:
/// an object set down a little into a table rests on it), else on the plane z = `floor`.
pub fn rest_height(c: &Vector3<f64>, half_height: f64, fixed: &[Object], floor: f64) -> f64 {
    let top = fixed
        .iter()
        .map(|o| o.shape.bounding_box())
        .filter(|b| b.lo.x <= c.x && c.x <= b.hi.x && b.lo.y <= c.y && c.y <= b.hi.y)
        .map(|b| b.hi.z)
        .filter(|z| *z <= c.z)
        .fold(floor, f64::max);
    top + half_height
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Vec<Object> {
        let text = "[[object]]\nname = \"table\"\nbox = { lo = [0, 0, 0], hi = [1, 1, 0.5] }\n\
                    [[object]]\nname = \"shelf\"\nbox = { lo = [0, 0, 0.9], hi = [1, 1, 1.0] }\n";
        pbt_scene::parse(text, "t.toml").unwrap().objects
    }

    #[test]
    fn a_release_rests_on_the_highest_surface_below_the_centre() {
        let t = table();
        // Above the table, below the shelf: on the table.
        assert_eq!(
            rest_height(&Vector3::new(0.5, 0.5, 0.7), 0.05, &t, 0.0),
            0.55
        );
        // Set down 1 mm into the table: still on it, not on the floor.
        assert_eq!(
            rest_height(&Vector3::new(0.5, 0.5, 0.549), 0.05, &t, 0.0),
            0.55
        );
        // Beside it: the floor.
        assert_eq!(
            rest_height(&Vector3::new(2.0, 0.5, 0.7), 0.05, &t, 0.0),
            0.05
        );
        // Above the shelf: on the shelf.
        assert_eq!(
            rest_height(&Vector3::new(0.5, 0.5, 1.2), 0.05, &t, 0.0),
            1.05
        );
    }
}
