//! `pbt plan` as a user runs it; every path re-checked by `tools/workspace-ref/validate_path.py`,
//! which shares no code with the planner (NumPy FK, its own exact segment–box distance).

use serde_json::Value;
use std::io::Write;
use std::process::{Command, Output, Stdio};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../..");

fn pbt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pbt"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap()
}

fn python() -> String {
    std::env::var("PBT_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

/// Hands a `pbt plan --json` output to the independent validator (`validate_path.py` with
/// `args`) and fails with its verdict unless it finds the path sound.
fn validate(plan: &Output, args: &[&str], what: &str) {
    assert!(
        plan.status.success(),
        "{}",
        String::from_utf8_lossy(&plan.stdout)
    );
    let mut child = Command::new(python())
        .arg("validate_path.py")
        .args(args)
        .current_dir(format!("{ROOT}/tools/workspace-ref"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(&plan.stdout).unwrap();
    let checked = child.wait_with_output().unwrap();
    assert!(
        checked.status.success(),
        "{what}: {}{}",
        String::from_utf8_lossy(&checked.stdout),
        String::from_utf8_lossy(&checked.stderr)
    );
}

/// Plans and hands the JSON to the independent validator; returns the plan.
fn plan_checked(scene: &str, from: &str, to: &str) -> Value {
    let out = pbt(&[
        "plan", "--scene", scene, "--from", from, "--to", to, "--json",
    ]);
    validate(
        &out,
        &["--scene", scene, "--goal", to],
        &format!("{scene} {from} → {to}"),
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

const FOLDED: &str = "PP:0,3.14159,0,3.14159";

#[test]
fn folded_to_behind_the_table_wall_bends_both_units() {
    let v = plan_checked("table", FOLDED, "BB:0.09345,0.95162,-0.04525,1.76230");
    assert_eq!(v["mode_switches"], 2);
    let wps = v["waypoints"].as_array().unwrap();
    // A switch is two waypoints at one q, before and after the clutch dwell.
    let switch = wps
        .windows(2)
        .find(|w| w[0]["modes"] != w[1]["modes"])
        .unwrap();
    assert_eq!(switch[0]["q"], switch[1]["q"]);
    assert!(switch[1]["t"].as_f64().unwrap() - switch[0]["t"].as_f64().unwrap() >= 0.25);
    assert!(v["planning_time_us"].as_f64().unwrap() > 0.0);
}

#[test]
fn into_the_tunnel_unfolds_and_bends() {
    let v = plan_checked("tunnel", FOLDED, "BP:0,1.3,0,1.0");
    assert_eq!(v["mode_switches"], 1);
    let v = plan_checked("tunnel", "BP:0,1.2,0,1.0", "BP:0,-1.2,0,1.0");
    assert_eq!(v["mode_switches"], 0, "no switch where none is needed");
}

#[test]
fn the_same_seed_prints_the_same_path() {
    let run = |seed: &str| {
        let out = pbt(&[
            "plan",
            "--scene",
            "tunnel",
            "--from",
            FOLDED,
            "--to",
            "BB:0,1.2,0,0.4",
            "--seed",
            seed,
            "--json",
        ]);
        let mut v: Value = serde_json::from_slice(&out.stdout).unwrap();
        v.as_object_mut().unwrap().remove("planning_time_us");
        v
    };
    assert_eq!(run("7"), run("7"));
}

#[test]
fn a_target_by_position_and_the_refusals() {
    let out = pbt(&[
        "plan",
        "--scene",
        "table",
        "--from",
        FOLDED,
        "--target",
        "0.293,0.023,0.309",
        "--json",
    ]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ok"], true, "{v}");
    let last = v["waypoints"].as_array().unwrap().last().unwrap().clone();
    let q: Vec<String> = last["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.to_string())
        .collect();
    let fk = pbt(&[
        "fk",
        "--modes",
        last["modes"].as_str().unwrap(),
        "--q",
        &q.join(","),
        "--json",
    ]);
    let ee: Value = serde_json::from_slice(&fk.stdout).unwrap();
    for (k, want) in [0.293, 0.023, 0.309].iter().enumerate() {
        assert!((ee["ee"][k].as_f64().unwrap() - want).abs() < 1e-9, "{ee}");
    }
    let refused = |args: &[&str], phrase: &str| {
        let out = pbt(args);
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["ok"], false);
        let e = v["error"].as_str().unwrap();
        assert!(e.contains(phrase), "`{phrase}` not in: {e}");
    };
    refused(
        &[
            "plan",
            "--scene",
            "table",
            "--from",
            FOLDED,
            "--to",
            "BB:0,0,0,0",
            "--json",
        ],
        "the goal is in collision: unit 2 lower link touches `shelf`",
    );
    refused(
        &[
            "plan",
            "--scene",
            "table",
            "--from",
            FOLDED,
            "--target",
            "0.3,0,0.2",
            "--json",
        ],
        "every branch collides with `front wall`",
    );
    refused(
        &[
            "plan", "--scene", "table", "--from", FOLDED, "--target", "2,0,0", "--json",
        ],
        "goal unreachable in any mode",
    );
    let bad = pbt(&["plan", "--from", "PP:0,1", "--to", FOLDED]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("has 4 joints"));
}

/// The wrist demonstration's part (configs/scenes/ur5_cavity_demo.toml), in a box open away
/// from the UR5 behind a 6 cm gap: the planner reaches it with the wrist bending, from the
/// wrist bent in the gap (the demo's step before), and the independent validator agrees the path
/// is clear and ends with the tool there; with the wrist straight (P) every configuration
/// reaching it collides, and the planner says so.
#[test]
fn the_cavity_part_is_reached_only_with_the_bending_wrist() {
    const CONFIG: &str = "configs/pbt_wrist_ur5.toml";
    const SCENE: &str = "configs/scenes/ur5_cavity_demo.toml";
    const PART: &str = "0.56123,-0.01211,0.15505";
    const BENT_IN_GAP: &str = "B:0.1741,-1.9739,-1.5817,-1.1568,1.5708,0,0,-1.5";
    let out = pbt(&[
        "plan",
        "-c",
        CONFIG,
        "-s",
        SCENE,
        "--from",
        BENT_IN_GAP,
        "--target",
        PART,
        "--modes",
        "B",
        "--json",
    ]);
    let scene_file = format!("{ROOT}/{SCENE}");
    validate(
        &out,
        &[
            "--arm",
            "ur5",
            "--scene-file",
            &scene_file,
            "--target",
            PART,
        ],
        "into the cavity",
    );
    for from in [BENT_IN_GAP, "B:0.1741,-1.9739,-1.5817,-1.1568,1.5708,0,0,0"] {
        let out = pbt(&[
            "plan", "-c", CONFIG, "-s", SCENE, "--from", from, "--target", PART, "--modes", "P",
        ]);
        let said = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(
            said.contains("the goal is in collision")
                && said.contains("configurations reaching the target tried (modes P)"),
            "{said}"
        );
    }
}
