//! `pbt simulate` as a user runs it: the passive coupled arm keeps its energy, a gravity
//! torque holds it, a torque file drives it, bad input names what is wrong.

use serde_json::Value;
use std::process::{Command, Output};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../..");

fn pbt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pbt"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap()
}

fn run_json(args: &[&str]) -> Value {
    let out = pbt(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn series(v: &Value, key: &str) -> Vec<Vec<f64>> {
    v[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn the_passive_coupled_arm_keeps_its_energy_over_ten_seconds() {
    for (modes, q0) in [
        ("PP", "0,1.2,0.3,2.0"),
        ("PB", "0,1.0,0.5,0.8"),
        ("BP", "0.2,0.6,0,1.5"),
        ("BB", "0,1.0,0.5,0.8"),
    ] {
        let v = run_json(&[
            "simulate",
            "--config",
            "configs/two_module_arm.toml",
            "--modes",
            modes,
            "--q0",
            q0,
            "--qd0",
            "1,0,-1,0",
            "--duration",
            "10",
            "--json",
        ]);
        assert_eq!(v["integrator"], "rk4");
        let t = v["t"].as_array().unwrap();
        assert_eq!(t.len(), 10_001, "every step printed");
        assert!((t[10_000].as_f64().unwrap() - 10.0).abs() < 1e-9);
        let e: Vec<f64> = v["energy"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let worst = e
            .iter()
            .map(|x| ((x - e[0]) / e[0]).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "{modes}: relative energy drift {worst:e}");
        let qd = series(&v, "qd");
        let moving = qd
            .iter()
            .map(|r| r.iter().map(|x| x.abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(
            moving > 1.0,
            "{modes}: the arm really moves ({moving} rad/s)"
        );
    }
}

#[test]
fn gravity_torques_hold_the_arm_and_a_torque_file_drives_it() {
    let held = run_json(&[
        "simulate",
        "--config",
        "configs/two_module_arm.toml",
        "--modes",
        "BB",
        "--q0",
        "0.3,0.8,-0.2,-0.6",
        "--duration",
        "1",
        "--torque",
        "gravity",
        "--json",
    ]);
    let q = series(&held, "q");
    let last = q.last().unwrap();
    for (a, b) in last.iter().zip(&q[0]) {
        assert!((a - b).abs() < 1e-9, "held: {last:?} vs {:?}", q[0]);
    }
    // A constant 0.5 N·m on φ₁ of the straight BB arm from t = 0.1 s: φ₁ accelerates at
    // 0.5 / I_zz, which the file's second row stops at t = 0.3 s.
    let dir = std::env::temp_dir().join(format!("pbt-simulate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("torque.csv");
    std::fs::write(&file, "t,tau1,tau2,tau3,tau4\n0.1,0.5,0,0,0\n0.3,0,0,0,0\n").unwrap();
    let v = run_json(&[
        "simulate",
        "--config",
        "configs/two_module_arm.toml",
        "--modes",
        "BB",
        "--q0",
        "0,0,0,0",
        "--duration",
        "0.5",
        "--torque",
        file.to_str().unwrap(),
        "--json",
    ]);
    let qd = series(&v, "qd");
    assert!(
        qd[100][0].abs() < 1e-12,
        "nothing before 0.1 s: {}",
        qd[100][0]
    );
    assert!(qd[300][0] > 0.0, "spun up by 0.3 s");
    assert!(
        (qd[500][0] - qd[300][0]).abs() < 1e-9,
        "coasting after: {} vs {}",
        qd[500][0],
        qd[300][0]
    );
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "0.1,0.5,0\n").unwrap();
    let out = pbt(&[
        "simulate",
        "--config",
        "configs/two_module_arm.toml",
        "--duration",
        "0.1",
        "--torque",
        bad.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("bad.csv:1") && err.contains("4 joint torques"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn with_motors_the_rotors_slow_the_fall() {
    let args = |motors: bool| {
        let mut a = vec![
            "simulate",
            "--config",
            "configs/two_module_arm.toml",
            "--modes",
            "BB",
            "--q0",
            "0,0.3,0,0",
            "--duration",
            "0.3",
            "--json",
        ];
        if motors {
            a.push("--motors");
        }
        run_json(&a)
    };
    let rigid = series(&args(false), "q");
    let geared = series(&args(true), "q");
    let fall = |q: &[Vec<f64>]| q.last().unwrap()[1] - q[0][1];
    assert!(fall(&rigid) > 0.1, "the rigid arm falls: {}", fall(&rigid));
    assert!(
        fall(&geared) > 0.0 && fall(&geared) < 0.8 * fall(&rigid),
        "rotor inertia and friction slow it: {} vs {}",
        fall(&geared),
        fall(&rigid)
    );
}
