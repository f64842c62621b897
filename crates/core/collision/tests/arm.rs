//! The arm's capsules at configurations whose geometry is worked out by hand from the
//! conventions' formulas (not through pbt-kinematics), and collision outcomes in the reference
//! scenes reasoned from the box coordinates.

use nalgebra::Vector3;
use pbt_collision::{
    ArmCapsule, CollisionError, CollisionModel, Contact, ModelOptions, Piece, PieceKind,
    ScissorModel, SelfContact,
};
use pbt_model::{ArmSpec, HostArm, ModeString, Size, UnitSpec};
use pbt_scene::{reference, Scene};
use std::f64::consts::{FRAC_PI_2, PI};

type V3 = Vector3<f64>;

fn v(x: f64, y: f64, z: f64) -> V3 {
    V3::new(x, y, z)
}

fn m(s: &str) -> ModeString {
    s.parse().unwrap()
}

fn piece(unit: usize, kind: PieceKind) -> Piece {
    Piece { unit, kind }
}

fn rod(unit: usize, lower: bool, positive: bool) -> Piece {
    piece(unit, PieceKind::Rod { lower, positive })
}

fn empty() -> Scene {
    reference("free").unwrap()
}

/// Large + medium, no tool (the reference two-unit arm).
fn two_units() -> ArmSpec {
    ArmSpec::demo_two_units()
}

fn model(arm: &ArmSpec, scene: &Scene, options: ModelOptions) -> CollisionModel {
    CollisionModel::new(arm, scene, options).unwrap()
}

fn assert_capsules(got: &[ArmCapsule], expected: &[(Piece, V3, V3, f64)]) {
    assert_eq!(got.len(), expected.len(), "{got:#?}");
    for (g, (p, a, b, r)) in got.iter().zip(expected) {
        assert_eq!(g.piece, *p);
        assert!((g.a - a).norm() < 1e-12, "{p}: start {:?} != {a:?}", g.a);
        assert!((g.b - b).norm() < 1e-12, "{p}: end {:?} != {b:?}", g.b);
        assert_eq!(g.radius, *r, "{p}");
    }
}

/// θ = 0: both modes are the same straight stack, t₁ + 2l₁ + t₂ + 2l₂ = 0.63 m tall; φ only
/// spins it. Each unit keeps its own radius (0.04, 0.03) unless overridden.
#[test]
fn stretched_arm_is_a_straight_stack() {
    let arm = two_units();
    let mdl = model(&arm, &empty(), ModelOptions::default());
    let mut c = mdl.checker();
    let z = |h: f64| v(0.0, 0.0, h);
    let expect = |r1: f64, r2: f64| {
        vec![
            (piece(1, PieceKind::Motor), z(0.0), z(0.06), r1),
            (piece(1, PieceKind::Lower), z(0.06), z(0.22), r1),
            (piece(1, PieceKind::Upper), z(0.22), z(0.38), r1),
            (piece(2, PieceKind::Motor), z(0.38), z(0.43), r2),
            (piece(2, PieceKind::Lower), z(0.43), z(0.53), r2),
            (piece(2, PieceKind::Upper), z(0.53), z(0.63), r2),
        ]
    };
    for modes in ["BB", "PP", "BP", "PB"] {
        let caps = c.capsules(&[0.7, 0.0, -1.1, 0.0], &m(modes)).unwrap();
        assert_capsules(caps, &expect(0.04, 0.03));
    }
    let r03 = ModelOptions {
        radius: Some(0.03),
        ..ModelOptions::default()
    };
    let mdl = model(&arm, &empty(), r03);
    let caps = mdl
        .checker()
        .capsules(&[0.0; 4], &m("BB"))
        .unwrap()
        .to_vec();
    assert_capsules(&caps, &expect(0.03, 0.03));
    // Along the arm: each piece starts where the previous ended.
    let along: Vec<[f64; 2]> = caps.iter().map(|c| c.along).collect();
    for (k, h) in [0.0, 0.06, 0.22, 0.38, 0.43, 0.53].iter().enumerate() {
        assert!((along[k][0] - h).abs() < 1e-12, "{along:?}");
    }
}

/// Folded (θ = π): the scissor collapses onto S1 (mid = S3 = S1); its rods lie flat, the side
/// hinges at S1 ± (l, 0, 0), turned by φ.
#[test]
fn folded_prismatic_units() {
    let arm = two_units();
    let axis_model = model(&arm, &empty(), ModelOptions::default());
    let q = [0.0, PI, 0.0, PI];
    let caps = axis_model
        .checker()
        .capsules(&q, &m("PP"))
        .unwrap()
        .to_vec();
    let z = |h: f64| v(0.0, 0.0, h);
    assert_capsules(
        &caps,
        &[
            (piece(1, PieceKind::Motor), z(0.0), z(0.06), 0.04),
            (piece(1, PieceKind::Lower), z(0.06), z(0.06), 0.04),
            (piece(1, PieceKind::Upper), z(0.06), z(0.06), 0.04),
            (piece(2, PieceKind::Motor), z(0.06), z(0.11), 0.03),
            (piece(2, PieceKind::Lower), z(0.11), z(0.11), 0.03),
            (piece(2, PieceKind::Upper), z(0.11), z(0.11), 0.03),
        ],
    );
    // Rhombus model, unit 1 turned by φ₁ = π/2: its local x is world +y.
    let rhombus = ModelOptions {
        scissor: ScissorModel::Rhombus,
        ..ModelOptions::default()
    };
    let rhombus_model = model(&arm, &empty(), rhombus);
    let caps = rhombus_model
        .checker()
        .capsules(&[FRAC_PI_2, PI, 0.0, PI], &m("PP"))
        .unwrap()
        .to_vec();
    let (s1, s2) = (z(0.06), z(0.11));
    let (h1p, h1n) = (v(0.0, 0.16, 0.06), v(0.0, -0.16, 0.06));
    let (h2p, h2n) = (v(0.0, 0.10, 0.11), v(0.0, -0.10, 0.11));
    assert_capsules(
        &caps,
        &[
            (piece(1, PieceKind::Motor), z(0.0), s1, 0.04),
            (rod(1, true, true), s1, h1p, 0.04),
            (rod(1, true, false), s1, h1n, 0.04),
            (rod(1, false, true), h1p, s1, 0.04),
            (rod(1, false, false), h1n, s1, 0.04),
            (piece(2, PieceKind::Motor), s1, s2, 0.03),
            (rod(2, true, true), s2, h2p, 0.03),
            (rod(2, true, false), s2, h2n, 0.03),
            (rod(2, false, true), h2p, s2, 0.03),
            (rod(2, false, false), h2n, s2, 0.03),
        ],
    );
}

/// Half folded (θ = π/2) rhombus: hinges at S1 + (±l sin 45°, 0, l cos 45°), S3 at 2 l cos 45°.
#[test]
fn half_folded_rhombus() {
    let arm = ArmSpec::from_units("one", vec![UnitSpec::from_size(Size::Large)]);
    let options = ModelOptions {
        scissor: ScissorModel::Rhombus,
        ..ModelOptions::default()
    };
    let mdl = model(&arm, &empty(), options);
    let caps = mdl
        .checker()
        .capsules(&[0.0, FRAC_PI_2], &m("P"))
        .unwrap()
        .to_vec();
    let k = 0.16 * std::f64::consts::FRAC_PI_4.sin();
    let (s1, s3) = (v(0.0, 0.0, 0.06), v(0.0, 0.0, 0.06 + 2.0 * k));
    let (hp, hn) = (v(k, 0.0, 0.06 + k), v(-k, 0.0, 0.06 + k));
    assert_capsules(
        &caps,
        &[
            (piece(1, PieceKind::Motor), v(0.0, 0.0, 0.0), s1, 0.04),
            (rod(1, true, true), s1, hp, 0.04),
            (rod(1, true, false), s1, hn, 0.04),
            (rod(1, false, true), hp, s3, 0.04),
            (rod(1, false, false), hn, s3, 0.04),
        ],
    );
}

/// Bending: unit 1 turns its upper half-link by θ₁ about y at mid (z = 0.22); unit 2 rides on
/// it and adds θ₂. Ry(θ)·e_z = (sin θ, 0, cos θ), so the pieces lie in the x–z plane.
#[test]
fn bending_units_at_plus_and_minus_theta() {
    let arm = two_units();
    let mdl = model(&arm, &empty(), ModelOptions::default());
    let mut c = mdl.checker();
    for (t1, t2) in [(0.7, 0.0), (-0.7, 0.0), (0.5, -1.2), (-1.5, 1.9)] {
        let dir = |t: f64| v(t.sin(), 0.0, t.cos());
        let mid1 = v(0.0, 0.0, 0.22);
        let end1 = mid1 + dir(t1) * 0.16;
        let top2 = end1 + dir(t1) * 0.05;
        let mid2 = top2 + dir(t1) * 0.10;
        let end2 = mid2 + dir(t1 + t2) * 0.10;
        let caps = c.capsules(&[0.0, t1, 0.0, t2], &m("BB")).unwrap();
        assert_capsules(
            caps,
            &[
                (
                    piece(1, PieceKind::Motor),
                    v(0.0, 0.0, 0.0),
                    v(0.0, 0.0, 0.06),
                    0.04,
                ),
                (piece(1, PieceKind::Lower), v(0.0, 0.0, 0.06), mid1, 0.04),
                (piece(1, PieceKind::Upper), mid1, end1, 0.04),
                (piece(2, PieceKind::Motor), end1, top2, 0.03),
                (piece(2, PieceKind::Lower), top2, mid2, 0.03),
                (piece(2, PieceKind::Upper), mid2, end2, 0.03),
            ],
        );
    }
    // φ₁ = π/2 turns the bending plane to y–z: local x is world +y.
    let caps = c.capsules(&[FRAC_PI_2, 0.5, 0.0, 0.0], &m("BP")).unwrap();
    let end1 = v(0.0, 0.16 * 0.5f64.sin(), 0.22 + 0.16 * 0.5f64.cos());
    assert!((caps[2].b - end1).norm() < 1e-12, "{:?}", caps[2]);
}

/// A tool offset adds `unit_end → ee` with the last unit's radius.
#[test]
fn tool_piece() {
    let mut arm = two_units();
    arm.tool_offset = 0.06;
    let mdl = model(&arm, &empty(), ModelOptions::default());
    let caps = mdl
        .checker()
        .capsules(&[0.0; 4], &m("BB"))
        .unwrap()
        .to_vec();
    let tool = caps.last().unwrap();
    assert_eq!(tool.piece, piece(0, PieceKind::Tool));
    assert!((tool.a - v(0.0, 0.0, 0.63)).norm() < 1e-12);
    assert!((tool.b - v(0.0, 0.0, 0.69)).norm() < 1e-12);
    assert_eq!(tool.radius, 0.03);
}

/// UR5 at q = 0 by the DH table (worked by hand): o1 = (0, 0, d1); the upper arm and forearm
/// run along −x (a2, a3); d4 steps along −y, d5 along −z, d6 along −y to the flange at
/// (−0.81725, −0.19145, −0.005491). The small unit's motor continues along the flange's z (−y).
#[test]
fn ur5_links_at_zero() {
    let mut arm = ArmSpec::from_units("wrist", vec![UnitSpec::from_size(Size::Small)]);
    arm.host = Some(HostArm::ur5());
    let mdl = model(&arm, &empty(), ModelOptions::default());
    let q = [0.0; 8];
    let caps = mdl.checker().capsules(&q, &m("B")).unwrap().to_vec();
    let o = [
        v(0.0, 0.0, 0.0),
        v(0.0, 0.0, 0.089159),
        v(-0.425, 0.0, 0.089159),
        v(-0.81725, 0.0, 0.089159),
        v(-0.81725, -0.10915, 0.089159),
        v(-0.81725, -0.10915, 0.089159 - 0.09465),
        v(-0.81725, -0.10915 - 0.0823, 0.089159 - 0.09465),
    ];
    let radii = [0.060, 0.050, 0.040, 0.040, 0.040, 0.035];
    let mut expected: Vec<(Piece, V3, V3, f64)> = (0..6)
        .map(|k| {
            let link = piece(0, PieceKind::HostLink(k as u8 + 1));
            (link, o[k], o[k + 1], radii[k])
        })
        .collect();
    let y = v(0.0, -1.0, 0.0);
    expected.push((piece(1, PieceKind::Motor), o[6], o[6] + y * 0.03, 0.02));
    expected.push((
        piece(1, PieceKind::Lower),
        o[6] + y * 0.03,
        o[6] + y * 0.08,
        0.02,
    ));
    expected.push((
        piece(1, PieceKind::Upper),
        o[6] + y * 0.08,
        o[6] + y * 0.13,
        0.02,
    ));
    assert_capsules(&caps, &expected);
}

fn table_model() -> CollisionModel {
    let scene = reference("table").unwrap();
    model(&two_units(), &scene, ModelOptions::for_scene(&scene))
}

/// `table`, r = 0.03 everywhere.
#[test]
fn table_scene_outcomes() {
    let mdl = table_model();
    let mut c = mdl.checker();
    let id = |name: &str| (0..5).find(|&i| mdl.object_name(i) == name).unwrap();
    // Straight up: unit 2's lower link reaches z = 0.53, 0.02 below the shelf (x, y = 0 lies
    // in its footprint [−0.35, 0.05] × [−0.35, 0.35]); the pieces below are ≥ 0.12 away.
    let hit = c.collides(&[0.0; 4], &m("BB")).unwrap();
    assert_eq!(
        hit,
        Some(Contact {
            piece: piece(2, PieceKind::Lower),
            object: id("shelf"),
        })
    );
    // Unit 1 bent a right angle towards +x: its upper link runs (0, 0, 0.22) → (0.16, 0, 0.22),
    // 0.02 short of the front wall (x ≥ 0.18, z ≤ 0.30).
    let hit = c.collides(&[0.0, FRAC_PI_2, 0.0, 0.0], &m("BB")).unwrap();
    assert_eq!(
        hit,
        Some(Contact {
            piece: piece(1, PieceKind::Upper),
            object: id("front wall"),
        })
    );
    // The same towards −y meets the post (y ≤ −0.18 from x −0.06 to 0.06, up to z 0.40): the
    // upper link ends at y = −0.16, 0.02 short of it.
    let hit = c
        .collides(&[-FRAC_PI_2, FRAC_PI_2, 0.0, 0.0], &m("BB"))
        .unwrap();
    assert_eq!(hit.map(|h| mdl.object_name(h.object)), Some("post"));
    // Folded in its box: the nearest obstacle is the table, 0.035 below the base: 0.005 clear.
    let folded = [0.0, PI, 0.0, PI];
    assert_eq!(c.collides(&folded, &m("PP")).unwrap(), None);
    let gap = c.clearance(&folded, &m("PP")).unwrap().unwrap();
    assert_eq!(gap.piece, piece(1, PieceKind::Motor));
    assert_eq!(mdl.object_name(gap.object), "table");
    assert!((gap.distance - 0.005).abs() < 1e-12, "{gap:?}");
    // Half folded unit 1 (2·0.16·cos 1 = 0.173 m), unit 2 bent a right angle towards +x: its
    // upper link ends at (0.10, 0, 0.383), 0.08 short of the wall and 0.17 under the shelf.
    assert_eq!(
        c.collides(&[0.0, 2.0, 0.0, FRAC_PI_2], &m("PB")).unwrap(),
        None
    );
    // Pushed into the shelf's underside: the signed clearance goes below −r.
    let up = c.clearance(&[0.0; 4], &m("BB")).unwrap().unwrap();
    assert_eq!(mdl.object_name(up.object), "shelf");
    // unit 2's upper link [0.53, 0.63] passes through the 5 cm shelf: deepest 2.5 cm inside.
    assert!((up.distance - (-0.025 - 0.03)).abs() < 1e-12, "{up:?}");
}

/// `tunnel`: walls at |y| ≥ 0.08, ceiling from z = 0.50, floor top −0.035.
#[test]
fn tunnel_scene_outcomes() {
    let scene = reference("tunnel").unwrap();
    let mdl = model(&two_units(), &scene, ModelOptions::for_scene(&scene));
    let mut c = mdl.checker();
    let name = |hit: Option<Contact>| hit.map(|h| (h.piece, mdl.object_name(h.object)));
    // Straight up: unit 2's lower link [0.43, 0.53] enters the ceiling; the motor below ends
    // at 0.43, 0.07 clear.
    assert_eq!(
        name(c.collides(&[0.0; 4], &m("PP")).unwrap()),
        Some((piece(2, PieceKind::Lower), "ceiling"))
    );
    // Bent sideways (φ₁ = π/2: towards +y): unit 1's upper link reaches y = 0.16 > 0.08.
    assert_eq!(
        name(
            c.collides(&[FRAC_PI_2, FRAC_PI_2, 0.0, 0.0], &m("BB"))
                .unwrap()
        ),
        Some((piece(1, PieceKind::Upper), "wall +y"))
    );
    // Bent along the corridor (+x) at z = 0.22: 0.08 from both walls, 0.28 under the ceiling;
    // the nearest obstacle is the floor under the base motor.
    let along = [0.0, FRAC_PI_2, 0.0, 0.0];
    assert_eq!(c.collides(&along, &m("BB")).unwrap(), None);
    let gap = c.clearance(&along, &m("BB")).unwrap().unwrap();
    assert_eq!(mdl.object_name(gap.object), "floor");
    assert!((gap.distance - 0.005).abs() < 1e-12);
    // Towards −x, unit 2 bending 0.5 rad further down: its tip at (−0.398, 0, 0.172), clear.
    assert_eq!(
        c.collides(&[PI, FRAC_PI_2, 0.0, 0.5], &m("BB")).unwrap(),
        None
    );
}

/// No obstacles: nothing collides and there is no clearance to report.
#[test]
fn free_scene_never_collides() {
    let mdl = model(&two_units(), &empty(), ModelOptions::default());
    let mut c = mdl.checker();
    assert_eq!(c.collides(&[0.3, 1.0, -0.4, 2.0], &m("BB")).unwrap(), None);
    assert_eq!(c.clearance(&[0.3, 1.0, -0.4, 2.0], &m("BB")).unwrap(), None);
}

/// Three medium units bent 2 rad each in one plane curl back to the base. In the x–z plane
/// (cumulative angle α from +z): motor 0.05, lower 0.10, bend, upper 0.10 per unit, so unit 3's
/// upper link ends next to unit 1's motor.
#[test]
fn self_collision_of_a_curled_arm() {
    let arm = ArmSpec::from_units("three", vec![UnitSpec::from_size(Size::Medium); 3]);
    let mdl = model(&arm, &empty(), ModelOptions::default());
    let mut c = mdl.checker();
    let modes = m("BBB");
    let q = [0.0, 2.0, 0.0, 2.0, 0.0, 2.0];
    let dir = |a: f64| v(a.sin(), 0.0, a.cos());
    let mut p = v(0.0, 0.0, 0.0);
    for k in 0..3 {
        let before = 2.0 * k as f64;
        p += dir(before) * 0.15 + dir(before + 2.0) * 0.10;
    }
    let caps = c.capsules(&q, &modes).unwrap();
    let tip = caps.last().unwrap().b;
    assert!((tip - p).norm() < 1e-12, "{tip:?} vs {p:?}");
    // The tip's nearest point on unit 1's motor (x = y = 0, 0 ≤ z ≤ 0.05) is the base origin,
    // since the tip lies below it.
    assert!(p.z < 0.0);
    let expected_gap = p.norm() - 0.06;
    assert!(expected_gap < 0.0);
    assert_eq!(
        c.self_collides(&q, &modes).unwrap(),
        Some(SelfContact {
            a: piece(1, PieceKind::Motor),
            b: piece(3, PieceKind::Upper),
        })
    );
    let s = c.self_clearance(&q, &modes).unwrap().unwrap();
    assert_eq!(
        (s.a, s.b),
        (piece(1, PieceKind::Motor), piece(3, PieceKind::Upper))
    );
    assert!((s.distance - expected_gap).abs() < 1e-12, "{s:?}");
}

/// Stretched and folded arms do not touch themselves: pieces nearer along the arm than their
/// radii add up (motor 2 is 0.05 long, r₁ + r₂ = 0.07) are not checked.
#[test]
fn no_self_collision_stretched_or_folded() {
    let mdl = model(&two_units(), &empty(), ModelOptions::default());
    let mut c = mdl.checker();
    for (q, modes) in [
        ([0.0; 4], "BB"),
        ([0.0, PI, 0.0, PI], "PP"),
        ([0.4, 1.0, 0.0, -1.0], "BB"),
    ] {
        assert_eq!(
            c.self_collides(&q, &m(modes)).unwrap(),
            None,
            "{q:?} {modes}"
        );
    }
    // Stretched, the closest checked pair is unit 2's motor and its upper link: 0.10 apart on
    // the axis (the lower link between), radii 0.03 + 0.03.
    let s = c.self_clearance(&[0.0; 4], &m("BB")).unwrap().unwrap();
    assert_eq!(
        (s.a, s.b),
        (piece(2, PieceKind::Motor), piece(2, PieceKind::Upper))
    );
    assert!((s.distance - 0.04).abs() < 1e-12, "{s:?}");
    // Folded flat, every pair is that near: none is checked.
    assert_eq!(
        c.self_clearance(&[0.0, PI, 0.0, PI], &m("PP")).unwrap(),
        None
    );
}

#[test]
fn bad_inputs_are_refused() {
    let options = ModelOptions {
        radius: Some(0.0),
        ..ModelOptions::default()
    };
    assert_eq!(
        CollisionModel::new(&two_units(), &empty(), options).unwrap_err(),
        CollisionError::Radius { radius: 0.0 }
    );
    let mdl = table_model();
    let e = mdl.checker().collides(&[0.0; 3], &m("BB")).unwrap_err();
    assert!(e.to_string().contains("3 values"), "{e}");
}
