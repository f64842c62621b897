//! Against an independent rigid-body library: the URDF export of the kinematics crate loaded into
//! Pinocchio (`tools/pinocchio-ref/pin_ref.py`) gives the same RNEA torques, mass matrix (CRBA),
//! gravity and energies to 1e-9.
//!
//! B-only chains compare every joint. With P units the URDF freezes each scissor at its θ; with
//! θ̇ = θ̈ = 0 for those units the frozen chain is exact for the other joints (their rows of τ and
//! M, and the energies), which is checked too. Needs `python3` with Pinocchio (`pip install pin`);
//! the test fails, it does not skip, when they are missing.

mod common;

use common::{arm, modes, random_state, ur5_arm};
use pbt_dynamics::Dynamics;
use pbt_kinematics::{urdf, Arm};
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, Mode, ModeString, Size, UnitSpec};
use pbt_test_support::{pinocchio::Pinocchio, TempDir};
use serde_json::{json, Value};

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

/// Compares τ, M, g and the energies of `spec` in `m` with Pinocchio on `samples` random states.
fn check(
    pin: &mut Pinocchio,
    tag: &str,
    spec: &ArmSpec,
    m: &ModeString,
    samples: usize,
    seed: u64,
) {
    let kin = Arm::new(spec);
    let d = Dynamics::new(spec, m).unwrap();
    let idx = urdf::joint_indices(&kin, m);
    let mut rng = SplitMix64::new(seed);
    let dir = TempDir::new("dynamics-pin");
    for s in 0..samples {
        let (q, mut v, mut a) = random_state(spec, m, &mut rng);
        for (i, mode) in m.modes().iter().enumerate() {
            if *mode == Mode::Prismatic {
                v[spec.theta_index(i)] = 0.0;
                a[spec.theta_index(i)] = 0.0;
            }
        }
        let path = dir.join(format!("{tag}-{s}.urdf"));
        std::fs::write(&path, urdf::export(&kin, m, &q).unwrap()).unwrap();
        let pick = |x: &[f64]| -> Vec<f64> { idx.iter().map(|&i| x[i]).collect() };
        let (qu, vu, au) = (pick(&q), pick(&v), pick(&a));
        let what = format!("{tag} ({m}, sample {s}, q = {q:?})");

        let r = pin.ask(json!({"cmd": "rnea", "urdf": path, "q": qu, "v": vu, "a": au}));
        let names: Vec<String> = r["joint_names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap().to_string())
            .collect();
        assert_eq!(
            names,
            urdf::joint_names(&kin, m),
            "{what}: Pinocchio's joint order"
        );
        let tau_pin = floats(&r["tau"]);
        let tau = d.inverse_dynamics(&q, &v, &a).unwrap();
        for (k, &i) in idx.iter().enumerate() {
            assert!(
                close(tau[i], tau_pin[k]),
                "{what}: τ[{i}] ours {} vs Pinocchio {}",
                tau[i],
                tau_pin[k]
            );
        }

        let r = pin.ask(json!({"cmd": "crba", "urdf": path, "q": qu}));
        let mm = d.mass_matrix(&q).unwrap();
        for (ka, row) in r["M"].as_array().unwrap().iter().enumerate() {
            for (kb, x) in floats(row).into_iter().enumerate() {
                let ours = mm[(idx[ka], idx[kb])];
                assert!(
                    close(ours, x),
                    "{what}: M[{},{}] ours {ours} vs Pinocchio {x}",
                    idx[ka],
                    idx[kb]
                );
            }
        }

        let r = pin.ask(json!({"cmd": "gravity", "urdf": path, "q": qu}));
        let g_pin = floats(&r["g"]);
        let g = d.gravity_torques(&q).unwrap();
        for (k, &i) in idx.iter().enumerate() {
            assert!(
                close(g[i], g_pin[k]),
                "{what}: g[{i}] ours {} vs Pinocchio {}",
                g[i],
                g_pin[k]
            );
        }

        let r = pin.ask(json!({"cmd": "energy", "urdf": path, "q": qu, "v": vu}));
        let e = d.energy(&q, &v).unwrap();
        let (tk, tu) = (
            r["kinetic"].as_f64().unwrap(),
            r["potential"].as_f64().unwrap(),
        );
        assert!(
            close(e.kinetic, tk),
            "{what}: kinetic ours {} vs Pinocchio {tk}",
            e.kinetic
        );
        assert!(
            close(e.potential, tu),
            "{what}: potential ours {} vs Pinocchio {tu}",
            e.potential
        );
    }
}

#[test]
fn bending_chains_match_pinocchio() {
    let mut pin = Pinocchio::start();
    for n in 1..=4 {
        let m: ModeString = "B".repeat(n).parse().unwrap();
        check(
            &mut pin,
            &format!("b{n}"),
            &arm(n, 1.2),
            &m,
            6,
            100 + n as u64,
        );
    }
    // Large units only (the benchmark chains) and a payload-free arm without a tool.
    let large = ArmSpec::from_units("large", vec![UnitSpec::from_size(Size::Large); 3]);
    check(&mut pin, "large", &large, &modes("BBB"), 4, 7);
}

#[test]
fn chains_with_frozen_prismatic_units_match_pinocchio_for_the_other_joints() {
    let mut pin = Pinocchio::start();
    for (k, m) in ["P", "PB", "BP", "PP", "PBP", "BPB", "BBP"]
        .iter()
        .enumerate()
    {
        let m = modes(m);
        check(
            &mut pin,
            &format!("p{k}"),
            &arm(m.len(), 0.8),
            &m,
            4,
            200 + k as u64,
        );
    }
}

#[test]
fn ur5_with_a_small_unit_matches_pinocchio() {
    let mut pin = Pinocchio::start();
    for (k, m) in ["B", "P", "BB", "PB"].iter().enumerate() {
        let m = modes(m);
        check(
            &mut pin,
            &format!("ur5-{k}"),
            &ur5_arm(m.len(), 0.4),
            &m,
            4,
            300 + k as u64,
        );
    }
    // The wrist config shipped with the project.
    let spec =
        pbt_model::load(pbt_test_support::root().join("configs/pbt_wrist_ur5.toml")).unwrap();
    check(&mut pin, "ur5-config", &spec, &spec.modes.clone(), 3, 400);
}
