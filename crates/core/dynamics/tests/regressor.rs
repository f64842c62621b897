//! The regressor: `Y(q, q̇, q̈) π = τ` for the arm's own π and for random π on every mode
//! string (host arm included), and single columns against torques derived by hand.

mod common;

use common::{arm, cases, modes, random_state, uniform};
use pbt_dynamics::{Dynamics, ParameterKind, Regressor};
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, Size, UnitSpec};

fn times(y: &nalgebra::DMatrix<f64>, pi: &[f64]) -> Vec<f64> {
    (y * nalgebra::DVector::from_column_slice(pi))
        .iter()
        .copied()
        .collect()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
}

#[test]
fn the_arms_own_parameters_give_its_inverse_dynamics() {
    let mut rng = SplitMix64::new(17);
    for (spec, m) in cases() {
        let d = Dynamics::new(&spec, &m).unwrap();
        let r = Regressor::new(&d);
        assert_eq!(r.layout().len(), r.len());
        for _ in 0..20 {
            let (q, qd, qdd) = random_state(&spec, &m, &mut rng);
            let y = r.compute(&q, &qd, &qdd).unwrap();
            let tau = d.inverse_dynamics(&q, &qd, &qdd).unwrap();
            let yp = times(&y, r.parameters());
            assert!(close(&yp, &tau, 1e-9), "{m}: Yπ {yp:?} vs RNEA {tau:?}");
        }
    }
}

#[test]
fn any_parameters_give_the_inverse_dynamics_of_that_arm_plus_its_joint_terms() {
    let mut rng = SplitMix64::new(5);
    for (spec, m) in cases() {
        let d = Dynamics::new(&spec, &m).unwrap();
        let r = Regressor::new(&d);
        for _ in 0..5 {
            // Random numbers, not a physical body: linearity must hold for any π.
            let pi: Vec<f64> = (0..r.len()).map(|_| uniform(&mut rng, -2.0, 2.0)).collect();
            let (dp, joints) = r.dynamics_with(&pi).unwrap();
            assert_eq!(dp.inertial_parameters(), pi[..r.inertial_len()].to_vec());
            let (q, qd, qdd) = random_state(&spec, &m, &mut rng);
            let mut tau = dp.inverse_dynamics(&q, &qd, &qdd).unwrap();
            for (j, t) in tau.iter_mut().enumerate() {
                *t += joints[j].torque(qd[j], qdd[j]);
            }
            let yp = times(&r.compute(&q, &qd, &qdd).unwrap(), &pi);
            assert!(close(&yp, &tau, 1e-9), "{m}: Yπ {yp:?} vs RNEA {tau:?}");
        }
    }
}

fn column(r: &Regressor, name: &str) -> usize {
    r.layout()
        .iter()
        .position(|p| p.name == name)
        .unwrap_or_else(|| {
            let names: Vec<_> = r.layout().iter().map(|p| p.name.as_str()).collect();
            panic!("no parameter {name:?} in {names:?}")
        })
}

/// One large unit, B mode: φ about the base's z, θ about y at the middle.
#[test]
fn a_bending_unit_s_columns_match_hand_derived_torques() {
    let spec = ArmSpec::from_units("one", vec![UnitSpec::from_size(Size::Large)]);
    let d = Dynamics::new(&spec, &modes("B")).unwrap();
    let r = Regressor::new(&d);
    for &theta in &[0.0, 0.4, -1.1, 1.9] {
        // At rest: the upper link's first moment h_z along its axis, tilted by θ about y,
        // weighs `g h_z sin θ` about the joint; holding it takes the opposite.
        let y = r.compute(&[0.3, theta], &[0.0, 0.0], &[0.0, 0.0]).unwrap();
        let hz = column(&r, "unit 1 upper: hz");
        assert!(
            (y[(1, hz)] + 9.81 * theta.sin()).abs() < 1e-12,
            "{}",
            y[(1, hz)]
        );
        // A mass at the joint's origin has no moment about it.
        assert!(y[(1, column(&r, "unit 1 upper: m"))].abs() < 1e-12);
        // Nothing the base link carries loads the bending joint, whatever θ.
        assert!(y[(1, column(&r, "unit 1 base: hz"))].abs() < 1e-12);
        // θ̈ alone: the upper link's Iyy about the joint, nothing else of it.
        let y = r.compute(&[0.3, theta], &[0.0, 0.0], &[0.0, 2.5]).unwrap();
        let iyy = column(&r, "unit 1 upper: Iyy");
        assert!((y[(1, iyy)] - 2.5).abs() < 1e-12);
        // φ̈ alone turns the upper link about the world z: its z axis, tilted by θ, gives
        // `Izz' = Izz cos²θ + Ixx sin²θ + 2 Ixz sinθ cosθ` in the link's axes.
        let y = r.compute(&[0.3, theta], &[0.0, 0.0], &[1.5, 0.0]).unwrap();
        let (s, c) = theta.sin_cos();
        let base_izz = column(&r, "unit 1 base: Izz");
        assert!((y[(0, base_izz)] - 1.5).abs() < 1e-12);
        assert!((y[(0, column(&r, "unit 1 upper: Izz"))] - 1.5 * c * c).abs() < 1e-12);
        assert!((y[(0, column(&r, "unit 1 upper: Ixx"))] - 1.5 * s * s).abs() < 1e-12);
        assert!((y[(0, column(&r, "unit 1 upper: Ixz"))] + 3.0 * s * c).abs() < 1e-12);
    }
    // The joint terms: armature q̈, viscous q̇, Coulomb sign(q̇), each on its own row.
    let y = r.compute(&[0.0, 0.2], &[-0.7, 0.4], &[0.9, -1.3]).unwrap();
    let at = |n: &str| column(&r, n);
    assert_eq!(y[(0, at("φ1: armature"))], 0.9);
    assert_eq!(y[(0, at("φ1: viscous"))], -0.7);
    assert_eq!(y[(0, at("φ1: coulomb"))], -1.0);
    assert_eq!(y[(1, at("θ1: coulomb"))], 1.0);
    assert_eq!(y[(1, at("φ1: viscous"))], 0.0);
    assert_eq!(y[(0, at("θ1: armature"))], 0.0);
}

/// One large unit, P mode: the distal body slides by `2 l cos(θ/2)` along the axis.
#[test]
fn a_prismatic_unit_s_distal_mass_weighs_through_the_scissor() {
    let spec = ArmSpec::from_units("one", vec![UnitSpec::from_size(Size::Large)]);
    let l = spec.units[0].l;
    let d = Dynamics::new(&spec, &modes("P")).unwrap();
    let r = Regressor::new(&d);
    let m = column(&r, "unit 1 distal: m");
    for &theta in &[0.1, 1.0, 2.5, 3.0] {
        // Holding a mass at height z = t + 2 l cos(θ/2): τ_θ = m g dz/dθ = −m g l sin(θ/2).
        let y = r.compute(&[0.0, theta], &[0.0, 0.0], &[0.0, 0.0]).unwrap();
        let want = -9.81 * l * (0.5 * theta).sin();
        assert!((y[(1, m)] - want).abs() < 1e-12, "{} vs {want}", y[(1, m)]);
        // Accelerated along the axis: m (dz/dθ)² θ̈.
        let y = r.compute(&[0.0, theta], &[0.0, 0.0], &[0.0, 1.0]).unwrap();
        let dz = -l * (0.5 * theta).sin();
        assert!((y[(1, m)] - (want + dz * dz)).abs() < 1e-12);
    }
    // The rods are in π, four of them, three parameters each.
    let rods = r
        .layout()
        .iter()
        .filter(|p| matches!(p.kind, ParameterKind::Rod { .. }))
        .count();
    assert_eq!(rods, 12);
}

#[test]
fn wrong_lengths_are_refused() {
    let spec = arm(2, 0.0);
    let d = Dynamics::new(&spec, &modes("PB")).unwrap();
    let r = Regressor::new(&d);
    let mut out = vec![0.0; 3];
    assert!(r
        .compute_into(&[0.0; 4], &[0.0; 4], &[0.0; 4], &mut out)
        .is_err());
    assert!(r.compute(&[0.0; 3], &[0.0; 4], &[0.0; 4]).is_err());
    assert!(r.dynamics_with(&[1.0; 3]).is_err());
    let mut d2 = d.clone();
    assert!(d2.set_inertial_parameters(&[f64::NAN; 3]).is_err());
}

#[test]
fn an_identified_set_replaces_the_bodies_keeps_the_payload_on_top_and_is_checked_by_name() {
    let mut spec = arm(2, 0.0);
    let m = modes("BB");
    let d = Dynamics::new(&spec, &m).unwrap();
    let r = Regressor::new(&d);
    // An identified arm: every inertial parameter × 1.1, some friction.
    let mut pi: Vec<f64> = r.parameters().iter().map(|v| 1.1 * v).collect();
    let n = pi.len();
    pi[n - 2] = 0.4; // θ2: viscous
    spec.identified = vec![pbt_model::IdentifiedSet {
        modes: m,
        names: r.layout().iter().map(|p| p.name.clone()).collect(),
        parameters: pi.clone(),
    }];
    spec.payload = 0.5;
    let di = Dynamics::new(&spec, &m).unwrap();
    assert!(di.is_identified());
    assert_eq!(di.joint_terms()[3].viscous, 0.4);
    // Gravity of the identified bodies plus the 0.5 kg at the tool, one by one.
    let (q, z) = ([0.2, 0.7, -0.3, 0.9], [0.0; 4]);
    let (bare, _) = r.dynamics_with(&pi).unwrap();
    let unit = Dynamics::new(&arm(2, 1.0), &m)
        .unwrap()
        .gravity_torques(&q)
        .unwrap();
    let none = Dynamics::new(&arm(2, 0.0), &m)
        .unwrap()
        .gravity_torques(&q)
        .unwrap();
    let want: Vec<f64> = bare
        .gravity_torques(&q)
        .unwrap()
        .iter()
        .zip(unit.iter().zip(&none))
        .map(|(b, (u, n0))| b + 0.5 * (u - n0))
        .collect();
    let got = di.inverse_dynamics(&q, &z, &z).unwrap();
    for (a, b) in got.iter().zip(&want) {
        assert!((a - b).abs() < 1e-9, "{got:?} vs {want:?}");
    }
    // Other mode strings keep the mass model.
    assert!(!Dynamics::new(&spec, &modes("PB")).unwrap().is_identified());
    // A set written for another arm is refused, naming the first parameter that differs.
    spec.identified[0].names[3] = "unit 9 base: hz".into();
    let err = Dynamics::new(&spec, &m).unwrap_err().to_string();
    assert!(err.contains("parameter 3 is `unit 9 base: hz`"), "{err}");
    spec.identified[0].names.pop();
    let err = Dynamics::new(&spec, &m).unwrap_err().to_string();
    assert!(err.contains("parameters; this arm has"), "{err}");
}
