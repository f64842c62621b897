//! The arm's scene in the recording: every obstacle as the rerun archetype of its shape, static,
//! under `world/scene/<object>`, labelled with its name.

use crate::error::LogError;
use nalgebra::{UnitQuaternion, Vector3};
use pbt_scene::{Scene, Shape};
use rerun::RecordingStream;

/// Grey, half transparent: obstacles stay visible without hiding the arm.
fn grey() -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(140, 140, 150, 110)
}

/// An entity path part from an object name (`front wall` → `front_wall`).
pub fn entity_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The rotation taking +z to `dir` (a segment's direction).
fn z_to(dir: &Vector3<f64>) -> rerun::Quaternion {
    let q = UnitQuaternion::rotation_between(&Vector3::z(), dir).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let c = q.coords;
    rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32])
}

fn f3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Orange, opaque: what the gripper can pick up.
fn orange() -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(245, 130, 48, 255)
}

/// Logs every object of `scene` once, static: obstacles under `world/scene/<object>`, movable
/// objects (those with a mass) under [`crate::world::object`], where the world's state moves
/// them.
pub fn log_scene(rec: &RecordingStream, scene: &Scene) -> Result<(), LogError> {
    for o in &scene.objects {
        let (path, colour) = if o.is_movable() {
            (format!("{}/shape", crate::world::object(&o.name)), orange())
        } else {
            (format!("world/scene/{}", entity_name(&o.name)), grey())
        };
        let label = [o.name.clone()];
        let r = match &o.shape {
            Shape::Box(b) => rec.log_static(
                path.as_str(),
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [f3(&((b.lo + b.hi) * 0.5))],
                    [f3(&((b.hi - b.lo) * 0.5))],
                )
                .with_colors([colour])
                .with_fill_mode(rerun::FillMode::Solid)
                .with_labels(label),
            ),
            Shape::PosedBox { pose, half_extents } => {
                let c = pose.rotation.coords;
                rec.log_static(
                    path.as_str(),
                    &rerun::Boxes3D::from_centers_and_half_sizes(
                        [f3(&pose.translation.vector)],
                        [f3(half_extents)],
                    )
                    .with_quaternions([rerun::Quaternion::from_xyzw([
                        c.x as f32, c.y as f32, c.z as f32, c.w as f32,
                    ])])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid)
                    .with_labels(label),
                )
            }
            Shape::Sphere { center, radius } => rec.log_static(
                path.as_str(),
                &rerun::Ellipsoids3D::from_centers_and_radii([f3(center)], [*radius as f32])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid)
                    .with_labels(label),
            ),
            Shape::Capsule { a, b, radius } => rec.log_static(
                path.as_str(),
                &rerun::Capsules3D::from_lengths_and_radii(
                    [(b - a).norm() as f32],
                    [*radius as f32],
                )
                .with_translations([f3(a)])
                .with_quaternions([z_to(&(b - a))])
                .with_colors([colour])
                .with_labels(label),
            ),
            Shape::Cylinder { a, b, radius } => rec.log_static(
                path.as_str(),
                &rerun::Cylinders3D::from_lengths_and_radii(
                    [(b - a).norm() as f32],
                    [*radius as f32],
                )
                .with_centers([f3(&((a + b) * 0.5))])
                .with_quaternions([z_to(&(b - a))])
                .with_colors([colour])
                .with_fill_mode(rerun::FillMode::Solid)
                .with_labels(label),
            ),
            // A hull is drawn by its points and its bounding box's outline.
            Shape::Hull { points } => {
                let b = o.shape.bounding_box();
                rec.log_static(
                    format!("{path}/points").as_str(),
                    &rerun::Points3D::new(points.iter().map(|p| f3(&p.coords)))
                        .with_colors([colour])
                        .with_radii([0.004]),
                )
                .and_then(|_| {
                    rec.log_static(
                        path.as_str(),
                        &rerun::Boxes3D::from_centers_and_half_sizes(
                            [f3(&((b.lo + b.hi) * 0.5))],
                            [f3(&((b.hi - b.lo) * 0.5))],
                        )
                        .with_colors([colour])
                        .with_labels(label),
                    )
                })
            }
        };
        r.map_err(|e| LogError::rerun(&path, e))?;
    }
    Ok(())
}
