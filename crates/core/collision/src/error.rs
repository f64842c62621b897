/// Why a collision model could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CollisionError {
    /// A capsule radius that is not positive and finite.
    #[error("capsule radius {radius} must be positive and finite")]
    Radius {
        /// The value given.
        radius: f64,
    },
    /// The hull's points span no volume.
    #[error("the convex hull of {points} points is degenerate")]
    DegenerateHull {
        /// How many points it was given.
        points: usize,
    },
    /// A scene object could not be prepared.
    #[error("object `{name}`: {source}")]
    Object {
        /// The object's name.
        name: String,
        /// Why.
        source: Box<CollisionError>,
    },
}
