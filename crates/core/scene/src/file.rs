//! Scene files: TOML with `[[object]]` and `[[region]]` tables, errors naming file, line, field.

use crate::shape::{Aabb, Nominal, Object, Region, Scene, Shape};
use nalgebra::{Point3, Vector3};
use pbt_model::{isometry_xyz_rpy, parse_as, ConfigError};
use serde::Deserialize;
use std::collections::HashSet;
use std::path::Path;
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    name: Option<String>,
    description: Option<String>,
    capsule_radius: Option<Spanned<f64>>,
    #[serde(default, rename = "object")]
    objects: Vec<Spanned<RawObject>>,
    #[serde(default, rename = "region")]
    regions: Vec<Spanned<RawRegion>>,
    #[serde(default, rename = "nominal")]
    nominals: Vec<Spanned<RawNominal>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNominal {
    name: Spanned<String>,
    q: Vec<f64>,
    spread: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    name: Spanned<String>,
    #[serde(rename = "box")]
    aabb: Option<Spanned<BoxSpec>>,
    posed_box: Option<PosedBoxSpec>,
    sphere: Option<SphereSpec>,
    capsule: Option<SegmentSpec>,
    cylinder: Option<SegmentSpec>,
    hull: Option<HullSpec>,
    mass: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRegion {
    name: Spanned<String>,
    #[serde(rename = "box")]
    aabb: Option<BoxSpec>,
    boxes: Option<Vec<BoxSpec>>,
}

/// `{ lo = [..], hi = [..] }` or per axis `{ x = [a, b], y = .., z = .. }` (an axis left out is
/// unbounded).
#[derive(Deserialize)]
#[serde(try_from = "RawBox")]
struct BoxSpec(Aabb);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    lo: Option<[f64; 3]>,
    hi: Option<[f64; 3]>,
    x: Option<[f64; 2]>,
    y: Option<[f64; 2]>,
    z: Option<[f64; 2]>,
}

impl TryFrom<RawBox> for BoxSpec {
    type Error = String;
    fn try_from(r: RawBox) -> Result<Self, String> {
        let per_axis = r.x.is_some() || r.y.is_some() || r.z.is_some();
        let corners = r.lo.is_some() || r.hi.is_some();
        let b = match (corners, per_axis) {
            (true, true) => return Err("give `lo`/`hi` or `x`/`y`/`z`, not both".into()),
            (false, false) => return Err("a box needs `lo` and `hi` (or `x`/`y`/`z`)".into()),
            (true, false) => match (r.lo, r.hi) {
                (Some(lo), Some(hi)) => Aabb::new(lo, hi),
                (None, _) => return Err("`lo` is missing".into()),
                (_, None) => return Err("`hi` is missing".into()),
            },
            (false, true) => {
                let all = [f64::NEG_INFINITY, f64::INFINITY];
                let [x, y, z] = [r.x, r.y, r.z].map(|v| v.unwrap_or(all));
                Aabb::new([x[0], y[0], z[0]], [x[1], y[1], z[1]])
            }
        };
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            let (lo, hi) = (b.lo[i], b.hi[i]);
            if lo.is_nan() || hi.is_nan() {
                return Err(format!("{axis} bound is NaN"));
            }
            if lo > hi {
                return Err(format!("{axis} runs from {lo} to {hi}: lower above upper"));
            }
        }
        Ok(BoxSpec(b))
    }
}

#[derive(Deserialize)]
#[serde(try_from = "RawPosedBox")]
struct PosedBoxSpec(Shape);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPosedBox {
    center: [f64; 3],
    half_extents: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

impl TryFrom<RawPosedBox> for PosedBoxSpec {
    type Error = String;
    fn try_from(r: RawPosedBox) -> Result<Self, String> {
        finite("center", &r.center)?;
        finite("rpy", &r.rpy)?;
        if !r.half_extents.iter().all(|h| h.is_finite() && *h >= 0.0) {
            return Err(format!(
                "half_extents {:?} must be finite and not negative",
                r.half_extents
            ));
        }
        Ok(PosedBoxSpec(Shape::PosedBox {
            pose: isometry_xyz_rpy(r.center, r.rpy),
            half_extents: Vector3::from(r.half_extents),
        }))
    }
}

#[derive(Deserialize)]
#[serde(try_from = "RawSphere")]
struct SphereSpec(Shape);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSphere {
    center: [f64; 3],
    radius: f64,
}

impl TryFrom<RawSphere> for SphereSpec {
    type Error = String;
    fn try_from(r: RawSphere) -> Result<Self, String> {
        finite("center", &r.center)?;
        positive("radius", r.radius)?;
        Ok(SphereSpec(Shape::Sphere {
            center: Vector3::from(r.center),
            radius: r.radius,
        }))
    }
}

/// Two points and a radius: a capsule or a cylinder (which one is decided by the key).
#[derive(Deserialize)]
#[serde(try_from = "RawSegment")]
struct SegmentSpec {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSegment {
    a: [f64; 3],
    b: [f64; 3],
    radius: f64,
}

impl TryFrom<RawSegment> for SegmentSpec {
    type Error = String;
    fn try_from(r: RawSegment) -> Result<Self, String> {
        finite("a", &r.a)?;
        finite("b", &r.b)?;
        positive("radius", r.radius)?;
        Ok(SegmentSpec {
            a: Vector3::from(r.a),
            b: Vector3::from(r.b),
            radius: r.radius,
        })
    }
}

#[derive(Deserialize)]
#[serde(try_from = "RawHull")]
struct HullSpec(Shape);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHull {
    points: Vec<[f64; 3]>,
}

impl TryFrom<RawHull> for HullSpec {
    type Error = String;
    fn try_from(r: RawHull) -> Result<Self, String> {
        for p in &r.points {
            finite("points", p)?;
        }
        let points: Vec<Point3<f64>> = r.points.iter().map(|p| Point3::from(*p)).collect();
        if !spans_volume(&points) {
            return Err(format!(
                "{} points do not span a volume: a hull needs four not in one plane",
                points.len()
            ));
        }
        Ok(HullSpec(Shape::Hull { points }))
    }
}

/// Whether some four of the points form a tetrahedron of non-negligible volume.
fn spans_volume(points: &[Point3<f64>]) -> bool {
    let Some(p0) = points.first() else {
        return false;
    };
    let farthest = |score: &dyn Fn(&Point3<f64>) -> f64| {
        points
            .iter()
            .map(|p| (score(p), p))
            .fold((0.0, p0), |best, c| if c.0 > best.0 { c } else { best })
    };
    let (d1, p1) = farthest(&|p| (p - p0).norm());
    if d1 == 0.0 {
        return false;
    }
    let u = (p1 - p0) / d1;
    let (d2, p2) = farthest(&|p| (p - p0).cross(&u).norm());
    if d2 <= 1e-9 * d1 {
        return false;
    }
    let n = (p1 - p0).cross(&(p2 - p0)).normalize();
    let (d3, _) = farthest(&|p| (p - p0).dot(&n).abs());
    d3 > 1e-9 * d1
}

fn finite(field: &str, v: &[f64; 3]) -> Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("`{field}` {v:?} is not finite"))
    }
}

fn positive(field: &str, v: f64) -> Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!("`{field}` = {v} must be positive and finite"))
    }
}

/// Reads a scene file.
pub fn load(path: impl AsRef<Path>) -> Result<Scene, ConfigError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut scene = parse(&text, path)?;
    scene.source = Some(path.to_path_buf());
    Ok(scene)
}

/// Parses scene text; `path` names the file in messages (and gives the default name).
pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<Scene, ConfigError> {
    let path = path.as_ref();
    let raw: RawScene = parse_as(text, path)?;
    let invalid = |offset: usize, field: String, reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        line: Some(line_of(text, offset)),
        unit: None,
        field,
        reason,
    };
    if let Some(r) = &raw.capsule_radius {
        positive("capsule_radius", *r.get_ref())
            .map_err(|reason| invalid(r.span().start, "capsule_radius".into(), reason))?;
    }
    let mut names = HashSet::new();
    let mut objects = Vec::with_capacity(raw.objects.len());
    for spanned in raw.objects {
        let start = spanned.span().start;
        let o = spanned.into_inner();
        let name = o.name.get_ref().clone();
        if !names.insert(name.clone()) {
            let reason = "another object has this name".to_string();
            return Err(invalid(o.name.span().start, "object.name".into(), reason));
        }
        let label = format!("object \"{name}\"");
        let mass = o.mass.map(|m| (*m.get_ref(), m.span().start));
        if let Some(b) = &o.aabb {
            if !b.get_ref().0.is_bounded() {
                let reason = "an obstacle box must be bounded (inf is for regions)".to_string();
                return Err(invalid(b.span().start, format!("{label}.box"), reason));
            }
        }
        let mut shapes: Vec<Shape> = [
            o.aabb.map(|b| Shape::Box(b.into_inner().0)),
            o.posed_box.map(|s| s.0),
            o.sphere.map(|s| s.0),
            o.capsule.map(|s| Shape::Capsule {
                a: s.a,
                b: s.b,
                radius: s.radius,
            }),
            o.cylinder.map(|s| Shape::Cylinder {
                a: s.a,
                b: s.b,
                radius: s.radius,
            }),
            o.hull.map(|s| s.0),
        ]
        .into_iter()
        .flatten()
        .collect();
        if shapes.len() != 1 {
            let reason = format!(
                "give exactly one shape (box, posed_box, sphere, capsule, cylinder, hull), not {}",
                shapes.len()
            );
            return Err(invalid(start, label, reason));
        }
        if let Some(Shape::Cylinder { a, b, .. }) = shapes.first() {
            if a == b {
                let reason = "the cylinder's `a` and `b` coincide".to_string();
                return Err(invalid(start, format!("{label}.cylinder"), reason));
            }
        }
        if let Some((m, at)) = mass {
            if !(m.is_finite() && m > 0.0) {
                let reason = format!("must be a positive mass [kg], got {m}");
                return Err(invalid(at, format!("{label}.mass"), reason));
            }
        }
        objects.push(Object {
            name,
            shape: shapes.remove(0),
            mass: mass.map(|(m, _)| m),
        });
    }
    let mut names = HashSet::new();
    let mut regions = Vec::with_capacity(raw.regions.len());
    for spanned in raw.regions {
        let start = spanned.span().start;
        let r = spanned.into_inner();
        let name = r.name.get_ref().clone();
        if !names.insert(name.clone()) {
            let reason = "another region has this name".to_string();
            return Err(invalid(r.name.span().start, "region.name".into(), reason));
        }
        let boxes: Vec<Aabb> = match (r.aabb, r.boxes) {
            (Some(b), None) => vec![b.0],
            (None, Some(bs)) if !bs.is_empty() => bs.into_iter().map(|b| b.0).collect(),
            _ => {
                let reason = "give `box` or a non-empty `boxes` list".to_string();
                return Err(invalid(start, format!("region \"{name}\""), reason));
            }
        };
        regions.push(Region { name, boxes });
    }
    let mut names = HashSet::new();
    let mut nominals = Vec::with_capacity(raw.nominals.len());
    for spanned in raw.nominals {
        let start = spanned.span().start;
        let n = spanned.into_inner();
        let name = n.name.get_ref().clone();
        if !names.insert(name.clone()) {
            let reason = "another nominal configuration has this name".to_string();
            return Err(invalid(n.name.span().start, "nominal.name".into(), reason));
        }
        let label = format!("nominal \"{name}\"");
        let reason = if n.q.len() != n.spread.len() {
            Some(format!(
                "`q` has {} values and `spread` {}: give one spread per joint",
                n.q.len(),
                n.spread.len()
            ))
        } else if n.q.is_empty() || n.q.iter().any(|v| !v.is_finite()) {
            Some("`q` must be a non-empty list of finite joint values".to_string())
        } else if n.spread.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            Some("every `spread` must be finite and ≥ 0".to_string())
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(invalid(start, label, reason));
        }
        nominals.push(Nominal {
            name,
            q: n.q,
            spread: n.spread,
        });
    }
    let name = raw.name.unwrap_or_else(|| {
        path.file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
    });
    Ok(Scene {
        name,
        description: raw.description,
        capsule_radius: raw.capsule_radius.map(|r| r.into_inner()),
        objects,
        regions,
        nominals,
        source: None,
    })
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&c| c == b'\n')
        .count()
        + 1
}
