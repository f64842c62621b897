//! The `pbt` binary as a user runs it.

use serde_json::Value;
use std::io::Write;
use std::process::{Command, Output, Stdio};

fn pbt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pbt"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../../.."))
        .output()
        .unwrap()
}

fn json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn fk_json_matches_the_papers_bp_formula() {
    let out = pbt(&[
        "fk",
        "--config",
        "configs/two_module_arm.toml",
        "--modes",
        "BP",
        "--q",
        "0.1,0.2,0.3,0.4",
        "--json",
    ]);
    let v = json(&out);
    // Large unit (l1 0.16, t1 0.06) then medium (l2 0.10, t2 0.05), tool 0.06 past the end.
    let (l1, t1, l2, t2, d) = (0.16_f64, 0.06, 0.10, 0.05, 0.06);
    let (phi1, th1, th2) = (0.1_f64, 0.2_f64, 0.4_f64);
    let r = l1 + t2 + 2.0 * l2 * (th2 / 2.0).cos() + d;
    let expect = [
        r * th1.sin() * phi1.cos(),
        r * th1.sin() * phi1.sin(),
        t1 + l1 + r * th1.cos(),
    ];
    let ee: Vec<f64> = serde_json::from_value(v["ee"].clone()).unwrap();
    for k in 0..3 {
        assert!((ee[k] - expect[k]).abs() < 1e-12, "{ee:?} vs {expect:?}");
    }
    let frames = v["frames"].as_array().unwrap();
    let mt = frames
        .iter()
        .find(|f| f["unit"] == 1 && f["name"] == "motor_top")
        .unwrap();
    assert_eq!(mt["matrix"][2][3].as_f64().unwrap(), t1);
    assert_eq!(mt["matrix"].as_array().unwrap().len(), 4);
}

#[test]
fn negative_numbers_are_values_not_flags() {
    // φ1 = −0.5 and θ1 = −0.2 (bending backwards), same BP formula as above.
    let out = pbt(&[
        "fk",
        "--config",
        "configs/two_module_arm.toml",
        "--modes",
        "BP",
        "--q",
        "-0.5,-0.2,0.3,0.4",
        "--json",
    ]);
    let v = json(&out);
    let (l1, t1, l2, t2, d) = (0.16_f64, 0.06, 0.10, 0.05, 0.06);
    let (phi1, th1, th2) = (-0.5_f64, -0.2_f64, 0.4_f64);
    let r = l1 + t2 + 2.0 * l2 * (th2 / 2.0).cos() + d;
    let expect = [
        r * th1.sin() * phi1.cos(),
        r * th1.sin() * phi1.sin(),
        t1 + l1 + r * th1.cos(),
    ];
    let ee: Vec<f64> = serde_json::from_value(v["ee"].clone()).unwrap();
    for k in 0..3 {
        assert!((ee[k] - expect[k]).abs() < 1e-12, "{ee:?} vs {expect:?}");
    }
    // A target with negative coordinates is reached, and the free angle may be negative.
    let out = pbt(&[
        "ik",
        "--config",
        "configs/two_module_arm.toml",
        "--modes",
        "BP",
        "--target",
        &format!("{},{},{}", ee[0], ee[1], ee[2]),
        "--free",
        "-0.1",
        "--json",
    ]);
    assert!(
        out.status.success() || out.status.code() == Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!String::from_utf8_lossy(&out.stderr).contains("unexpected argument"));
    let out = pbt(&[
        "can", "encode", "position", "--id", "1", "--deg", "-360", "--dps", "100",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn jacobian_json_has_three_rows_and_manipulability() {
    let v = json(&pbt(&[
        "jacobian",
        "--modes",
        "BB",
        "--q",
        "0.1,0.2,0.3,0.4",
        "--json",
    ]));
    let j = v["jacobian"].as_array().unwrap();
    assert_eq!(j.len(), 3);
    assert!(j.iter().all(|r| r.as_array().unwrap().len() == 4));
    assert!(v["manipulability"].as_f64().unwrap() > 0.0);
    // φ1 moves the tip tangentially: its column has no z component.
    assert_eq!(j[2][0].as_f64().unwrap(), 0.0);
}

#[test]
fn ik_json_solutions_reach_the_target() {
    let target = "0.05,0.02,0.55";
    let v = json(&pbt(&[
        "ik", "--modes", "PB", "--target", target, "--free", "0.3", "--json",
    ]));
    let sols = v["solutions"].as_array().unwrap();
    assert!(!sols.is_empty());
    for s in sols {
        assert_eq!(s["modes"], "PB");
        let q: Vec<String> = s["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.to_string())
            .collect();
        let fk = json(&pbt(&[
            "fk",
            "--modes",
            "PB",
            "--q",
            &q.join(","),
            "--json",
        ]));
        let ee: Vec<f64> = serde_json::from_value(fk["ee"].clone()).unwrap();
        let t = [0.05, 0.02, 0.55];
        assert!(
            ee.iter().zip(t).all(|(a, b)| (a - b).abs() < 1e-9),
            "{ee:?}"
        );
        assert!((s["q"][0].as_f64().unwrap() - 0.3).abs() < 1e-12);
    }
}

#[test]
fn unreachable_target_exits_1_with_reason() {
    let out = pbt(&["ik", "--modes", "BB", "--target", "0,0,3"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("out of reach"), "{err}");
}

#[test]
fn bad_config_names_file_line_and_field() {
    let dir = std::env::temp_dir().join(format!("pbt-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        "units = [\n  { size = \"large\" },\n  { size = \"medium\", theta_max = 4.0 },\n]\n",
    )
    .unwrap();
    let out = pbt(&["fk", "--config", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml:3") && err.contains("unit 2 (medium)") && err.contains("theta_max"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn batch_answers_every_line_in_order() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_pbt"))
        .args(["batch"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    {
        let mut stdin = child.stdin.take().unwrap();
        for k in 0..200 {
            let th = 0.1 + 0.01 * f64::from(k);
            writeln!(
                stdin,
                "{{\"cmd\":\"fk\",\"modes\":\"BP\",\"q\":[0,{th},0,0.2],\"id\":{k}}}"
            )
            .unwrap();
        }
        writeln!(
            stdin,
            "{{\"cmd\":\"ik\",\"modes\":\"any\",\"target\":[0.1,0,0.5]}}"
        )
        .unwrap();
        writeln!(stdin, "not json").unwrap();
    }
    let out = child.wait_with_output().unwrap();
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 202);
    for (k, l) in lines.iter().take(200).enumerate() {
        assert_eq!(l["id"], k);
    }
    assert!(!lines[200]["solutions"].as_array().unwrap().is_empty());
    assert!(lines[201]["error"].as_str().unwrap().contains("not JSON"));
    assert_eq!(
        out.status.code(),
        Some(1),
        "a failed line makes the exit code 1"
    );
}

#[test]
fn urdf_is_written_to_stdout() {
    let out = pbt(&[
        "urdf",
        "--config",
        "configs/pbt_wrist_ur5.toml",
        "--modes",
        "B",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("<?xml"));
    assert_eq!(
        text.matches("type=\"revolute\"").count(),
        8,
        "6 UR5 joints + φ + θ"
    );
}

#[test]
fn torque_reproduces_the_conventions_reference_value() {
    // Large unit, 9 kg at S3, folded (θ = π): τ_θ = −(m_scissor/2 + M)·g·l = −(1.5 + 9)·9.81·0.16.
    let v = json(&pbt(&[
        "torque",
        "--config",
        "configs/single_large.toml",
        "--modes",
        "P",
        "--q",
        "0,3.141592653589793",
        "--payload",
        "9",
        "--json",
    ]));
    let text = v.to_string();
    let expect = -(1.5 + 9.0) * 9.81 * 0.16;
    let theta = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["name"] == "θ1")
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        (theta["torque_nm"].as_f64().unwrap() - expect).abs() < 1e-9,
        "{text}"
    );
    // Two linear motors share it through r_lin = 3: τ_m = 2τ/3 together.
    let linear: f64 = v["motors"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["motor"]["role"] == "linear")
        .map(|m| m["torque_nm"].as_f64().unwrap())
        .sum();
    assert!((linear - 2.0 * expect / 3.0).abs() < 1e-9, "{text}");
}

#[test]
fn huge_or_infinite_seconds_are_refused_not_a_panic() {
    for args in [
        &[
            "driver",
            "swap",
            "--namespace",
            "x",
            "--module",
            "1",
            "--plugin",
            "sim",
            "--timeout",
            "inf",
        ][..],
        &[
            "hz",
            "kinematics",
            "--namespace",
            "x",
            "--duration",
            "1e300",
        ][..],
        &["echo", "events", "--namespace", "x", "--timeout", "-1"][..],
        &[
            "launch",
            "configs/two_module_arm.toml",
            "--no-build",
            "--duration",
            "nan",
        ][..],
    ] {
        let out = pbt(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("number of seconds"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
