//! FK against hand derivations, Jacobians against finite differences, IK round trips for every
//! mode and branch, and the paper's errata.

use nalgebra::{Rotation3, Vector3};
use pbt_kinematics::{Arm, FrameName, IkError, NumericIkOptions};
use pbt_model::{ArmSpec, ModeString, Size, UnitSpec};
use proptest::prelude::*;
use std::f64::consts::PI;

fn arm2() -> Arm {
    Arm::new(&ArmSpec::demo_two_units())
}

fn arm_with_tool(tool: f64) -> Arm {
    let mut spec = ArmSpec::demo_two_units();
    spec.tool_offset = tool;
    Arm::new(&spec)
}

fn modes(s: &str) -> ModeString {
    s.parse().unwrap()
}

fn rz(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), a)
}
fn ry(a: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), a)
}

/// End effector of a two-unit arm from the conventions' unit transform, written independently
/// with axis-angle rotations: `Tᵢ = Rz(φᵢ)·Tz(tᵢ)·PBTᵢ`.
fn reference_ee(spec: &ArmSpec, m: &str, q: [f64; 4]) -> Vector3<f64> {
    let mut r = Rotation3::identity();
    let mut p = Vector3::zeros();
    for (i, c) in m.chars().enumerate() {
        let u = &spec.units[i];
        let (phi, theta) = (q[2 * i], q[2 * i + 1]);
        r *= rz(phi);
        p += r * Vector3::new(0.0, 0.0, u.t);
        if c == 'P' {
            p += r * Vector3::new(0.0, 0.0, 2.0 * u.l * (theta / 2.0).cos());
        } else {
            p += r * Vector3::new(0.0, 0.0, u.l);
            r *= ry(theta);
            p += r * Vector3::new(0.0, 0.0, u.l);
        }
    }
    p + r * Vector3::new(0.0, 0.0, spec.tool_offset)
}

#[test]
fn fk_matches_independent_composition_in_every_mode() {
    let arm = arm_with_tool(0.03);
    for m in ["PP", "PB", "BP", "BB"] {
        for q in [
            [0.3, 0.7, -1.1, 0.4],
            [-2.0, 1.5, 0.5, -1.2],
            [1.0, 0.0, 2.5, 2.0_f64],
        ] {
            let mut q = q;
            for (i, c) in m.chars().enumerate() {
                if c == 'P' {
                    q[2 * i + 1] = q[2 * i + 1].abs();
                }
            }
            let ours = arm.ee(&q, &modes(m)).unwrap();
            let reference = reference_ee(arm.spec(), m, q);
            assert!(
                (ours - reference).norm() < 1e-12,
                "{m} {q:?}: {ours} vs {reference}"
            );
        }
    }
}

/// Erratum 1: PB-mode z includes unit 2's lower half-link l2.
#[test]
fn erratum1_pb_height_includes_unit2_lower_half_link() {
    let arm = arm2();
    let s = arm.spec();
    let (u1, u2) = (&s.units[0], &s.units[1]);
    let (phi1, th1, phi2, th2) = (0.4, 1.2, -0.3, 0.7);
    let p = arm.ee(&[phi1, th1, phi2, th2], &modes("PB")).unwrap();
    let z = u1.t + u2.t + 2.0 * u1.l * (th1 / 2.0).cos() + u2.l + u2.l * th2.cos();
    let x = u2.l * th2.sin() * (phi1 + phi2).cos();
    let y = u2.l * th2.sin() * (phi1 + phi2).sin();
    assert!((p - Vector3::new(x, y, z)).norm() < 1e-12);
    // The paper's printed z (without l2) is off by exactly l2.
    let printed = u1.t + u2.t + 2.0 * u1.l * (th1 / 2.0).cos() + u2.l * th2.cos();
    assert!((p.z - printed - u2.l).abs() < 1e-12);
}

/// The paper's BP forward kinematics is right as printed.
#[test]
fn bp_fk_matches_the_paper() {
    let arm = arm2();
    let s = arm.spec();
    let (u1, u2) = (&s.units[0], &s.units[1]);
    let (phi1, th1, th2) = (0.9, -0.8, 1.3);
    let p = arm.ee(&[phi1, th1, 2.2, th2], &modes("BP")).unwrap();
    let r = u1.l + u2.t + 2.0 * u2.l * (th2 / 2.0).cos();
    let expect = Vector3::new(
        r * th1.sin() * phi1.cos(),
        r * th1.sin() * phi1.sin(),
        u1.t + u1.l + r * th1.cos(),
    );
    assert!((p - expect).norm() < 1e-12);
}

/// Erratum 2: PB IK has four θ2 branches ±a, ±(π − a), not only the + root.
#[test]
fn erratum2_pb_has_four_branches() {
    let mut spec = ArmSpec::demo_two_units();
    spec.units[1].theta_max = PI; // so that π − a is within limits
    let arm = Arm::new(&spec);
    let m = modes("PB");
    let target = arm.ee(&[0.2, 2.4, 0.3, 0.5], &m).unwrap();
    let sols = arm.ik_analytic(&target, &m, Some(0.2)).unwrap();
    let mut th2: Vec<f64> = sols.iter().map(|s| s.q[3]).collect();
    th2.sort_by(f64::total_cmp);
    let a = 0.5_f64;
    let expect = [a - PI, -a, a, PI - a];
    assert_eq!(th2.len(), 4, "{sols:?}");
    for (g, e) in th2.iter().zip(expect) {
        assert!((g - e).abs() < 1e-9, "{th2:?}");
    }
    for s in &sols {
        assert!((arm.ee(&s.q, &m).unwrap() - target).norm() < 1e-9);
        assert!((s.q[0] - 0.2).abs() < 1e-12, "φ1 is the free angle");
    }
}

/// Erratum 3: BP IK with the target below unit 1's bending joint (|θ1| > π/2).
#[test]
fn erratum3_bp_theta1_beyond_half_pi() {
    let mut spec = ArmSpec::demo_two_units();
    spec.units[0].theta_max = 3.0;
    let arm = Arm::new(&spec);
    let m = modes("BP");
    let q = [0.5, 2.4, 0.0, 0.6];
    let target = arm.ee(&q, &m).unwrap();
    assert!(target.z < spec.units[0].t + spec.units[0].l);
    let sols = arm.ik_analytic(&target, &m, Some(0.0)).unwrap();
    assert_eq!(sols.len(), 2);
    assert!(sols
        .iter()
        .any(|s| (s.q[1] - 2.4).abs() < 1e-9 && (s.q[0] - 0.5).abs() < 1e-9));
    assert!(sols.iter().any(|s| (s.q[1] + 2.4).abs() < 1e-9));
    // The paper's arcsin form would give π − 2.4.
    let s = arm.spec();
    let d = (target - Vector3::new(0.0, 0.0, s.units[0].t + s.units[0].l)).norm();
    let paper = (target.x.hypot(target.y) / d).asin();
    assert!((paper - (PI - 2.4)).abs() < 1e-9);
}

/// Erratum 5: manipulability is the square root of det(J Jᵀ) with J 3×n (three factors).
#[test]
fn erratum5_manipulability_has_three_factors() {
    let arm = arm2();
    let m = modes("BB");
    let q = [0.1, 0.6, 0.8, -0.9];
    let j = arm.jacobian(&q, &m).unwrap();
    let eig = (&j * j.transpose()).symmetric_eigenvalues();
    let product: f64 = eig.iter().product();
    let w = arm.manipulability(&q, &m).unwrap();
    assert!((w - product.sqrt()).abs() < 1e-12);
    // PP moves on a line: rank 1, w = 0.
    assert_eq!(
        arm.manipulability(&[0.3, 1.0, 0.2, 0.5], &modes("PP"))
            .unwrap(),
        0.0
    );
}

#[test]
fn p_and_b_frames_agree_at_full_stretch() {
    let arm = arm2();
    for q in [[0.3, 0.0, -0.7, 0.0], [2.0, 0.0, 1.0, 0.0]] {
        let mut all = Vec::new();
        for m in ["PP", "PB", "BP", "BB"] {
            all.push(arm.frames(&q, &modes(m)).unwrap());
        }
        for frames in &all[1..] {
            for name in [
                FrameName::UnitBase,
                FrameName::MotorTop,
                FrameName::Mid,
                FrameName::UnitEnd,
                FrameName::EndEffector,
            ] {
                for unit in 0..=2 {
                    let a = all[0].iter().find(|f| f.unit == unit && f.name == name);
                    let b = frames.iter().find(|f| f.unit == unit && f.name == name);
                    if let (Some(a), Some(b)) = (a, b) {
                        assert!(
                            (a.pose.matrix() - b.pose.matrix()).norm() < 1e-12,
                            "{name} of unit {unit}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn side_hinges_and_segments_follow_the_rhombus() {
    let arm = arm2();
    let q = [0.0, 1.2, 0.0, 0.8];
    let m = modes("PP");
    let frames = arm.frames(&q, &m).unwrap();
    let u1 = &arm.spec().units[0];
    let s1 = frames
        .iter()
        .find(|f| f.unit == 1 && f.name == FrameName::MotorTop)
        .unwrap()
        .pose
        .p;
    let h = frames
        .iter()
        .find(|f| f.unit == 1 && f.name == FrameName::HingePos)
        .unwrap()
        .pose
        .p;
    let expect = s1 + Vector3::new(u1.l * 0.6_f64.sin(), 0.0, u1.l * 0.6_f64.cos());
    assert!((h - expect).norm() < 1e-12);
    let segs = arm.segments(&q, &m).unwrap();
    // Per P unit: motor + 4 rods; every rod is l long.
    assert_eq!(segs.len(), 10);
    for s in segs
        .iter()
        .filter(|s| s.unit == 1 && s.kind == pbt_kinematics::SegmentKind::Rod)
    {
        assert!(((s.b - s.a).norm() - u1.l).abs() < 1e-12);
    }
}

fn fd_jacobian(arm: &Arm, q: &[f64], m: &ModeString) -> nalgebra::Matrix3xX<f64> {
    let h = 1e-6;
    nalgebra::Matrix3xX::from_fn(q.len(), |r, c| {
        let mut a = q.to_vec();
        let mut b = q.to_vec();
        a[c] += h;
        b[c] -= h;
        (arm.ee(&a, m).unwrap()[r] - arm.ee(&b, m).unwrap()[r]) / (2.0 * h)
    })
}

fn mode_strategy(n: usize) -> impl Strategy<Value = String> {
    proptest::collection::vec(prop_oneof![Just('P'), Just('B')], n)
        .prop_map(|v| v.into_iter().collect())
}

/// q within limits for the modes.
/// Large, medium, medium, small: the numeric IK's test arm.
fn four_units() -> ArmSpec {
    let sizes = [Size::Large, Size::Medium, Size::Medium, Size::Small];
    ArmSpec::from_units("t", sizes.into_iter().map(UnitSpec::from_size).collect())
}

fn q_for(spec: &ArmSpec, m: &ModeString, u: &[f64]) -> Vec<f64> {
    let (lo, hi) = spec.joint_ranges(m);
    lo.iter()
        .zip(&hi)
        .zip(u)
        .map(|((a, b), t)| a + (b - a) * t)
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn jacobian_matches_finite_differences(m in mode_strategy(3), u in proptest::collection::vec(0.02f64..0.98, 6)) {
        let spec = ArmSpec::from_units("t", vec![UnitSpec::from_size(Size::Large), UnitSpec::from_size(Size::Medium), UnitSpec::from_size(Size::Small)]);
        let arm = Arm::new(&spec);
        let m: ModeString = m.parse().unwrap();
        let q = q_for(&spec, &m, &u);
        let j = arm.jacobian(&q, &m).unwrap();
        let fd = fd_jacobian(&arm, &q, &m);
        prop_assert!((&j - &fd).amax() < 1e-7, "{}\n{}", j, fd);
        let g = arm.geometric_jacobian(&q, &m).unwrap();
        prop_assert!((g.fixed_rows::<3>(0) - &j).amax() < 1e-14);
    }

    #[test]
    fn analytic_ik_round_trips_every_mode_and_branch(m in mode_strategy(2), u in proptest::collection::vec(0.02f64..0.98, 4), tool in 0.0f64..0.08) {
        let arm = arm_with_tool(tool);
        let m: ModeString = m.parse().unwrap();
        let mut q = q_for(arm.spec(), &m, &u);
        if m.to_string() == "PP" {
            q[0] = 0.0;
            q[2] = 0.0;
        }
        let target = arm.ee(&q, &m).unwrap();
        // The generating configuration's free angle, so that it must be among the solutions.
        let free = match m.to_string().as_str() {
            "PP" => q[1],
            "PB" => q[0],
            _ => q[2],
        };
        let sols = arm.ik_analytic(&target, &m, Some(free)).unwrap();
        prop_assert!(!sols.is_empty());
        for s in &sols {
            prop_assert!((arm.ee(&s.q, &m).unwrap() - target).norm() < 1e-9);
            prop_assert!(arm.check_limits(&s.q, &m).is_ok(), "{:?}", s.q);
        }
        let wrapped: Vec<f64> = q.iter().enumerate().map(|(k, v)| if k % 2 == 0 { pbt_kinematics::wrap_angle(*v) } else { *v }).collect();
        let found = sols.iter().any(|s| s.q.iter().zip(&wrapped).all(|(a, b)| {
            let d = (a - b).abs();
            d < 1e-7 || (d - 2.0 * PI).abs() < 1e-7
        }));
        prop_assert!(found, "generating q {:?} not among {:?}", wrapped, sols);
    }

    #[test]
    fn numeric_ik_reaches_fk_targets(m in mode_strategy(4), u in proptest::collection::vec(0.02f64..0.98, 8), seed in 0u64..1000) {
        let spec = four_units();
        let arm = Arm::new(&spec);
        let m: ModeString = m.parse().unwrap();
        let q = q_for(&spec, &m, &u);
        let target = arm.ee(&q, &m).unwrap();
        // 200 random starts: a target with a prismatic unit close to full stretch (θ → 0,
        // where its length stops changing with θ) is missed by the default 40 now and then
        // (`near_stretch_targets_need_more_starts`).
        let opts = NumericIkOptions { seed, restarts: 200, ..Default::default() };
        let s = arm.ik_numeric(&target, &m, &opts).unwrap();
        prop_assert!(s.residual_m <= 1e-6);
        prop_assert!((arm.ee(&s.q, &m).unwrap() - target).norm() <= 1e-6);
        prop_assert!(arm.check_limits(&s.q, &m).is_ok());
    }
}

#[test]
fn unreachable_targets_say_why() {
    let arm = arm2();
    let far = Vector3::new(0.0, 0.0, 5.0);
    for m in ["PP", "PB", "BP", "BB"] {
        let e = arm.ik_analytic(&far, &modes(m), None).unwrap_err();
        assert!(matches!(e, IkError::OutOfReach { .. }), "{m}: {e}");
        assert!(e.to_string().contains("out of reach"), "{e}");
    }
    let off = Vector3::new(0.1, 0.0, 0.4);
    assert!(matches!(
        arm.ik_analytic(&off, &modes("PP"), None),
        Err(IkError::OffAxis { .. })
    ));
    // Below the base: BP would need θ1 beyond θmax = 2.0.
    let below = Vector3::new(0.05, 0.0, -0.1);
    let e = arm.ik_analytic(&below, &modes("BP"), None).unwrap_err();
    assert!(matches!(e, IkError::JointLimit { .. }), "{e}");
    assert!(e.to_string().contains("below"), "{e}");
    let e = arm
        .ik_numeric(&far, &modes("BB"), &NumericIkOptions::default())
        .unwrap_err();
    assert!(matches!(e, IkError::NotConverged { .. }), "{e}");
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        arm.ik_analytic(&nan, &modes("BB"), None),
        Err(IkError::NonFiniteTarget(_))
    ));
}

#[test]
fn on_axis_targets() {
    let arm = arm2();
    let m = modes("PP");
    let q = [0.0, 1.0, 0.0, 1.0];
    let target = arm.ee(&q, &m).unwrap();
    let sols = arm.ik_analytic(&target, &m, None).unwrap();
    assert_eq!(sols.len(), 1);
    assert!((arm.ee(&sols[0].q, &m).unwrap() - target).norm() < 1e-12);
    // The same on-axis point in PB, BP, BB: θ2 = 0 or θ1 = 0 branches.
    for mm in ["PB", "BP", "BB"] {
        let sols = arm.ik_analytic(&target, &modes(mm), None).unwrap();
        assert!(!sols.is_empty(), "{mm}");
        for s in &sols {
            assert!(
                (arm.ee(&s.q, &modes(mm)).unwrap() - target).norm() < 1e-9,
                "{mm}"
            );
        }
    }
}

#[test]
fn any_mode_search_orders_by_manipulability() {
    let spec = ArmSpec::from_units(
        "t",
        vec![
            UnitSpec::from_size(Size::Large),
            UnitSpec::from_size(Size::Medium),
            UnitSpec::from_size(Size::Small),
        ],
    );
    let arm = Arm::new(&spec);
    let m = modes("BPB");
    let target = arm.ee(&[0.2, 0.5, 0.3, 0.8, -0.4, 0.6], &m).unwrap();
    let sols = arm
        .ik(&target, None, None, &NumericIkOptions::default())
        .unwrap();
    assert!(sols.iter().any(|s| s.modes == m));
    assert!(sols
        .windows(2)
        .all(|w| w[0].manipulability >= w[1].manipulability));
    for s in &sols {
        assert!((arm.ee(&s.q, &s.modes).unwrap() - target).norm() <= 1e-6);
    }
}

#[test]
fn host_arm_ur5_dh_home_pose() {
    // At q = 0 the UR5's standard DH chain puts the flange at
    // (a2 + a3, −(d4 + d6), d1 − d5) = (−0.81725, −0.19145, −0.005491) in the DH base frame.
    let text = "units = [{ size = \"small\" }]\n[host]\nkind = \"ur5\"\n";
    let spec = pbt_model::parse(text, "wrist.toml").unwrap();
    let arm = Arm::new(&spec);
    let m = modes("B");
    let frames = arm.frames(&[0.0; 8], &m).unwrap();
    let flange = frames
        .iter()
        .find(|f| f.name == FrameName::Host(6))
        .unwrap()
        .pose;
    assert!((flange.p - Vector3::new(-0.81725, -0.19145, 0.089159 - 0.09465)).norm() < 1e-12);
    // The wrist points along the flange's z, which at home is −y of the base.
    let ee = arm.ee(&[0.0; 8], &m).unwrap();
    let u = &spec.units[0];
    assert!((ee - (flange.p - Vector3::y() * (u.t + 2.0 * u.l))).norm() < 1e-12);
    let j = arm
        .jacobian(&[0.1, -1.0, 1.2, 0.3, 0.4, 0.5, 0.6, 0.7], &m)
        .unwrap();
    let fd = fd_jacobian(&arm, &[0.1, -1.0, 1.2, 0.3, 0.4, 0.5, 0.6, 0.7], &m);
    assert!((j - fd).amax() < 1e-7);
}

#[test]
fn bad_inputs_are_typed_errors() {
    let arm = arm2();
    assert!(arm.ee(&[0.0; 3], &modes("PP")).is_err());
    assert!(arm.ee(&[0.0; 4], &modes("PPP")).is_err());
    let e = arm
        .ee(&[0.0, f64::NAN, 0.0, 0.0], &modes("PP"))
        .unwrap_err();
    assert!(e.to_string().contains("q[1]"));
    let e = arm.ee(&[0.0; 5], &modes("PP")).unwrap_err().to_string();
    assert!(e.contains("[φ1, θ1, φ2, θ2]"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The accumulated J Jᵀ behind `manipulability` equals the one formed from the Jacobian.
    #[test]
    fn manipulability_equals_sqrt_det_of_the_formed_jacobian(m in mode_strategy(3), u in proptest::collection::vec(0.02f64..0.98, 6)) {
        let spec = ArmSpec::from_units("t", vec![UnitSpec::from_size(Size::Large), UnitSpec::from_size(Size::Medium), UnitSpec::from_size(Size::Small)]);
        let arm = Arm::new(&spec);
        let m: ModeString = m.parse().unwrap();
        let q = q_for(&spec, &m, &u);
        let j = arm.jacobian(&q, &m).unwrap();
        let jjt = &j * j.transpose();
        let det = jjt.determinant();
        let ours = arm.manipulability(&q, &m).unwrap();
        // Compared as determinants, to rounding of a 3×3 determinant of that scale: near a
        // singularity the square root magnifies the last bits (w ≈ 5e-7 differed by 7e-15).
        let scale = jjt.norm().max(1e-3).powi(3);
        prop_assert!(
            (ours * ours - det.max(0.0)).abs() <= 1e-12 * scale,
            "{} vs {} (det {})", ours, det.max(0.0).sqrt(), det
        );
    }
}

/// A case the property test above once drew: both prismatic units at θ = 0.063 rad, near full
/// stretch. From the middle of its range a start's steps toward θ = 0 shrink with sin(θ/2), and
/// the default 40 random starts ended 2.06 cm away (seed 467); 200 reach it.
#[test]
fn near_stretch_targets_need_more_starts() {
    let spec = four_units();
    let arm = Arm::new(&spec);
    let m: ModeString = "BBPP".parse().unwrap();
    let u = [
        0.6276652498393833,
        0.9687644854202658,
        0.5219251070099338,
        0.7922762839329996,
    ];
    let u: Vec<f64> = u.iter().copied().chain([0.02; 4]).collect();
    let target = arm.ee(&q_for(&spec, &m, &u), &m).unwrap();
    let opts = NumericIkOptions {
        seed: 467,
        restarts: 200,
        ..Default::default()
    };
    let s = arm.ik_numeric(&target, &m, &opts).unwrap();
    assert!(s.residual_m <= 1e-6, "{}", s.residual_m);
    assert!((arm.ee(&s.q, &m).unwrap() - target).norm() <= 1e-6);
}
