//! The collision model of an arm in a scene, and the allocation-free checker that queries it.

use crate::bvh::{box_gap, overlap, Bvh};
use crate::capsules::{ArmCapsule, Layout, Piece, ScissorModel};
use crate::distance::segment_segment_sq;
use crate::error::CollisionError;
use crate::obstacle::Obstacle;
use crate::touch::Touch;
use pbt_kinematics::{Arm, KinematicsError, NamedFrame};
use pbt_model::{ArmSpec, ModeString};
use pbt_scene::{Aabb, Scene};
use std::cell::Cell;

/// The conventions' UR5 link radii, links 1–6 `[m]`.
pub const UR5_LINK_RADII: [f64; 6] = [0.060, 0.050, 0.040, 0.040, 0.040, 0.035];

/// How the arm is turned into capsules.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelOptions {
    /// One radius for every PBT capsule (units and tool) `[m]`, e.g. 0.03 for the reference
    /// two-unit counts. By default, each unit's own `radius` (the tool takes the last unit's).
    pub radius: Option<f64>,
    /// How prismatic units are modelled. By default, [`ScissorModel::Axis`].
    pub scissor: ScissorModel,
    /// Host-arm link radii, links 1–6 `[m]`. By default, [`UR5_LINK_RADII`].
    pub host_radii: [f64; 6],
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            radius: None,
            scissor: ScissorModel::Axis,
            host_radii: UR5_LINK_RADII,
        }
    }
}

impl ModelOptions {
    /// The defaults with the scene's `capsule_radius` (what its reference counts use).
    pub fn for_scene(scene: &Scene) -> Self {
        ModelOptions {
            radius: scene.capsule_radius,
            ..ModelOptions::default()
        }
    }
}

/// A capsule of the arm touching an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Contact {
    /// The arm's piece.
    pub piece: Piece,
    /// The obstacle: its index in the scene's `objects`.
    pub object: usize,
}

/// The closest capsule–obstacle pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// Signed gap between the capsule's surface and the obstacle `[m]`: segment distance minus
    /// radius, ≤ 0 when they touch (see [`Obstacle::signed_distance`] for how deep it goes).
    pub distance: f64,
    /// The arm's piece.
    pub piece: Piece,
    /// The obstacle: its index in the scene's `objects`.
    pub object: usize,
}

/// What [`Checker::survey`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Survey {
    /// A piece touches an obstacle.
    Contact(Contact),
    /// Clear of the scene, but two pieces touch.
    SelfContact(SelfContact),
    /// Clear of everything: the nearest obstacle (`None` without obstacles).
    Clear(Option<Clearance>),
}

/// Two pieces of the arm touching each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SelfContact {
    /// The piece nearer the base.
    pub a: Piece,
    /// The piece nearer the tip.
    pub b: Piece,
}

/// The closest pair of pieces that are checked against each other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfClearance {
    /// Gap between the two capsules' surfaces `[m]`, ≤ 0 when they touch (not below minus
    /// the smaller radius).
    pub distance: f64,
    /// The piece nearer the base.
    pub a: Piece,
    /// The piece nearer the tip.
    pub b: Piece,
}

/// An arm in a scene, ready for collision queries; immutable, so threads can share it.
#[derive(Debug, Clone)]
pub struct CollisionModel {
    arm: Arm,
    options: ModelOptions,
    unit_radii: Vec<f64>,
    obstacles: Vec<Obstacle>,
    names: Vec<String>,
    bvh: Bvh,
}

impl CollisionModel {
    /// Builds the model; obstacles are prepared and the broad phase built once here.
    pub fn new(
        arm: &ArmSpec,
        scene: &Scene,
        options: ModelOptions,
    ) -> Result<Self, CollisionError> {
        let radii = options.radius.into_iter().chain(options.host_radii);
        if let Some(radius) = radii.into_iter().find(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(CollisionError::Radius { radius });
        }
        let unit_radii = arm
            .units
            .iter()
            .map(|u| options.radius.unwrap_or(u.radius))
            .collect();
        // An object with a mass is movable (a gripper picks it up): no obstacle.
        let fixed = || scene.objects.iter().filter(|o| !o.is_movable());
        let obstacles = fixed()
            .map(|o| {
                Obstacle::new(&o.shape).map_err(|e| CollisionError::Object {
                    name: o.name.clone(),
                    source: Box::new(e),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let boxes: Vec<Aabb> = obstacles.iter().map(|o| *o.bounds()).collect();
        Ok(CollisionModel {
            arm: Arm::new(arm),
            options,
            unit_radii,
            bvh: Bvh::new(&boxes),
            obstacles,
            names: fixed().map(|o| o.name.clone()).collect(),
        })
    }

    /// The arm's kinematics.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The options it was built with.
    pub fn options(&self) -> &ModelOptions {
        &self.options
    }

    /// The prepared obstacles, in the scene's order.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The name of obstacle `object` (an index from a [`Contact`] or [`Clearance`]).
    pub fn object_name(&self, object: usize) -> &str {
        self.names.get(object).map_or("?", String::as_str)
    }

    /// A checker with its own buffers; one per thread.
    pub fn checker(&self) -> Checker<'_> {
        let n = self.arm.spec().n_units();
        self.checker_with(CheckerBuffers {
            frames: Vec::with_capacity(8 * n + 8),
            capsules: Vec::with_capacity(5 * n + 7),
        })
    }

    /// A checker on buffers kept from an earlier one ([`Checker::into_buffers`]), so that a
    /// caller stepping every millisecond allocates nothing.
    pub fn checker_with(&self, buffers: CheckerBuffers) -> Checker<'_> {
        Checker {
            model: self,
            frames: buffers.frames,
            capsules: buffers.capsules,
        }
    }

    fn layout(&self) -> Layout<'_> {
        let spec = self.arm.spec();
        Layout {
            unit_radii: &self.unit_radii,
            tool_radius: self.unit_radii.last().copied().unwrap_or(0.0),
            host_radii: &self.options.host_radii,
            scissor: self.options.scissor,
            has_tool: spec.tool_offset != 0.0,
        }
    }
}

/// A [`Checker`]'s buffers, kept between checkers ([`CollisionModel::checker_with`]).
#[derive(Debug, Clone, Default)]
pub struct CheckerBuffers {
    frames: Vec<NamedFrame>,
    capsules: Vec<ArmCapsule>,
}

/// Runs queries on a [`CollisionModel`] without allocating: it keeps the frames and capsules of
/// the last configuration in buffers that grow once.
#[derive(Debug, Clone)]
pub struct Checker<'m> {
    model: &'m CollisionModel,
    frames: Vec<NamedFrame>,
    capsules: Vec<ArmCapsule>,
}

impl<'m> Checker<'m> {
    /// The model it queries.
    pub fn model(&self) -> &'m CollisionModel {
        self.model
    }

    /// Its buffers, for the next checker ([`CollisionModel::checker_with`]).
    pub fn into_buffers(self) -> CheckerBuffers {
        CheckerBuffers {
            frames: self.frames,
            capsules: self.capsules,
        }
    }

    /// The arm's capsules at `q` (base to tip), for drawing and other checks.
    pub fn capsules(
        &mut self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<&[ArmCapsule], KinematicsError> {
        self.model.arm.frames_into(q, modes, &mut self.frames)?;
        self.model
            .layout()
            .build(&self.frames, modes.modes(), &mut self.capsules);
        Ok(&self.capsules)
    }

    /// The first capsule (from the base) found touching an obstacle, or `None` when the arm is
    /// clear of the scene. Self-collision is [`Checker::self_collides`].
    pub fn collides(
        &mut self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Option<Contact>, KinematicsError> {
        self.collides_where(q, modes, |_| true)
    }

    /// [`Checker::collides`] for the pieces `keep` accepts, e.g. only the host arm's links
    /// (`|p| matches!(p.kind, PieceKind::HostLink(_))`) for the host alone.
    pub fn collides_where(
        &mut self,
        q: &[f64],
        modes: &ModeString,
        keep: impl Fn(&Piece) -> bool,
    ) -> Result<Option<Contact>, KinematicsError> {
        self.capsules(q, modes)?;
        Ok(self.contact_now(keep))
    }

    /// [`Checker::collides_where`] on the capsules of the last configuration.
    fn contact_now(&self, keep: impl Fn(&Piece) -> bool) -> Option<Contact> {
        let m = self.model;
        for c in self.capsules.iter().filter(|c| keep(&c.piece)) {
            let reach = capsule_box(c, c.radius);
            let mut hit = None;
            m.bvh.walk(
                |b| overlap(b, &reach),
                |i| {
                    let touches = m.obstacles[i].touches(&c.a, &c.b, c.radius);
                    if touches {
                        hit = Some(i);
                    }
                    touches
                },
                |i| *m.obstacles[i].bounds(),
            );
            if let Some(object) = hit {
                return Some(Contact {
                    piece: c.piece,
                    object,
                });
            }
        }
        None
    }

    /// Every capsule–obstacle pair that touches at `q`, with depth, point and normal (into
    /// `out`, cleared first): what a contact force needs. Self-contacts are not included.
    pub fn touches_all(
        &mut self,
        q: &[f64],
        modes: &ModeString,
        out: &mut Vec<Touch>,
    ) -> Result<(), KinematicsError> {
        out.clear();
        self.capsules(q, modes)?;
        let m = self.model;
        for (k, c) in self.capsules.iter().enumerate() {
            let reach = capsule_box(c, c.radius);
            m.bvh.walk(
                |b| overlap(b, &reach),
                |i| {
                    if m.obstacles[i].touches(&c.a, &c.b, c.radius) {
                        out.extend(crate::touch::touch(c, k, &m.obstacles[i], i));
                    }
                    false
                },
                |i| *m.obstacles[i].bounds(),
            );
        }
        Ok(())
    }

    /// The closest capsule–obstacle pair with its signed gap; `None` for a scene without objects.
    pub fn clearance(
        &mut self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Option<Clearance>, KinematicsError> {
        self.capsules(q, modes)?;
        let m = self.model;
        let best: Cell<Option<Clearance>> = Cell::new(None);
        let bound = || best.get().map_or(f64::INFINITY, |b| b.distance);
        for c in &self.capsules {
            let own = capsule_box(c, 0.0);
            m.bvh.walk(
                |b| {
                    let gap = box_gap(b, &own);
                    gap == 0.0 || gap - c.radius < bound()
                },
                |i| {
                    let d = m.obstacles[i].signed_distance(&c.a, &c.b) - c.radius;
                    if d < bound() {
                        best.set(Some(Clearance {
                            distance: d,
                            piece: c.piece,
                            object: i,
                        }));
                    }
                    false
                },
                |i| *m.obstacles[i].bounds(),
            );
        }
        let best = best.get();
        Ok(best)
    }

    /// The first obstacle contact, else the first self-contact, from one forward pass: what a
    /// planner's state check needs (`Survey::Clear(None)` when nothing touches).
    pub fn touches(&mut self, q: &[f64], modes: &ModeString) -> Result<Survey, KinematicsError> {
        self.capsules(q, modes)?;
        if let Some(c) = self.contact_now(|_| true) {
            return Ok(Survey::Contact(c));
        }
        Ok(self
            .self_contact_now()
            .map_or(Survey::Clear(None), Survey::SelfContact))
    }

    /// Everything collision-free IK asks of one configuration, from one forward pass: the
    /// first obstacle contact; if none, the first self-contact; if none, every piece's signed
    /// gap to its nearest obstacle (into `gaps`, in [`Checker::capsules`] order, `+∞` without
    /// obstacles) and the nearest pair.
    pub fn survey(
        &mut self,
        q: &[f64],
        modes: &ModeString,
        gaps: &mut Vec<f64>,
    ) -> Result<Survey, KinematicsError> {
        self.capsules(q, modes)?;
        gaps.clear();
        if let Some(c) = self.contact_now(|_| true) {
            return Ok(Survey::Contact(c));
        }
        if let Some(c) = self.self_contact_now() {
            return Ok(Survey::SelfContact(c));
        }
        Ok(Survey::Clear(self.gaps_now(gaps)))
    }

    /// Every piece's gap (into `gaps`) and whether the arm touches itself, from one forward
    /// pass (collision-free IK's continuous objective).
    pub(crate) fn gaps_and_self_contact(
        &mut self,
        q: &[f64],
        modes: &ModeString,
        gaps: &mut Vec<f64>,
    ) -> Result<bool, KinematicsError> {
        self.capsules(q, modes)?;
        self.gaps_now(gaps);
        Ok(self.self_contact_now().is_some())
    }

    /// Per-piece gaps of the last configuration into `out`; returns the nearest pair.
    fn gaps_now(&self, out: &mut Vec<f64>) -> Option<Clearance> {
        let m = self.model;
        out.clear();
        let mut nearest: Option<Clearance> = None;
        for c in &self.capsules {
            let own = capsule_box(c, 0.0);
            let best = Cell::new((f64::INFINITY, usize::MAX));
            m.bvh.walk(
                |b| {
                    let gap = box_gap(b, &own);
                    gap == 0.0 || gap - c.radius < best.get().0
                },
                |i| {
                    let d = m.obstacles[i].signed_distance(&c.a, &c.b) - c.radius;
                    if d < best.get().0 {
                        best.set((d, i));
                    }
                    false
                },
                |i| *m.obstacles[i].bounds(),
            );
            let (d, object) = best.get();
            out.push(d);
            if object != usize::MAX && nearest.is_none_or(|n| d < n.distance) {
                nearest = Some(Clearance {
                    distance: d,
                    piece: c.piece,
                    object,
                });
            }
        }
        nearest
    }

    /// The first pair of pieces found touching each other, among the pairs that are checked:
    /// those farther apart along the arm than their radii add up (nearer ones touch through the
    /// joints between them by construction; a scissor's rods never meet each other).
    pub fn self_collides(
        &mut self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Option<SelfContact>, KinematicsError> {
        self.capsules(q, modes)?;
        Ok(self.self_contact_now())
    }

    fn self_contact_now(&self) -> Option<SelfContact> {
        let mut found = None;
        self.each_self_pair(|a, b, sq| {
            let reach = a.radius + b.radius;
            if sq <= reach * reach {
                found = Some(SelfContact {
                    a: a.piece,
                    b: b.piece,
                });
                return true;
            }
            false
        });
        found
    }

    /// The closest pair of pieces among those [`Checker::self_collides`] checks; `None` when
    /// no pair is checked (short arms).
    pub fn self_clearance(
        &mut self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Option<SelfClearance>, KinematicsError> {
        self.capsules(q, modes)?;
        let mut best: Option<SelfClearance> = None;
        self.each_self_pair(|a, b, sq| {
            let d = sq.sqrt() - a.radius - b.radius;
            if best.is_none_or(|x| d < x.distance) {
                best = Some(SelfClearance {
                    distance: d,
                    a: a.piece,
                    b: b.piece,
                });
            }
            false
        });
        Ok(best)
    }

    /// Calls `f` with each checked pair and its squared axis distance until `f` returns true.
    fn each_self_pair(&self, mut f: impl FnMut(&ArmCapsule, &ArmCapsule, f64) -> bool) {
        let caps = &self.capsules;
        for (i, a) in caps.iter().enumerate() {
            for b in &caps[i + 1..] {
                if b.along[0] - a.along[1] <= a.radius + b.radius {
                    continue;
                }
                if f(a, b, segment_segment_sq(&a.a, &a.b, &b.a, &b.b)) {
                    return;
                }
            }
        }
    }
}

/// The segment's bounding box grown by `r`.
#[inline]
fn capsule_box(c: &ArmCapsule, r: f64) -> Aabb {
    Aabb {
        lo: c.a.inf(&c.b).add_scalar(-r),
        hi: c.a.sup(&c.b).add_scalar(r),
    }
}
