//! `pbt workspace` as a user runs it, held against an independent implementation of the
//! conventions (`tools/workspace-ref/workspace_ref.py`, NumPy) on the same random stream.

use serde_json::Value;
use std::process::{Command, Output};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../..");

fn python() -> String {
    std::env::var("PBT_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.current_dir(ROOT).output().unwrap();
    assert!(
        out.status.success(),
        "{:?}: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn pbt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pbt"))
        .args(args)
        .current_dir(ROOT)
        .output()
        .unwrap()
}

fn results(out: &Output) -> Vec<Value> {
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    v["results"].as_array().unwrap().clone()
}

fn reference(args: &[&str]) -> Vec<Value> {
    let script = format!("{ROOT}/tools/workspace-ref/workspace_ref.py");
    results(&run(Command::new(python()).arg(script).args(args)))
}

/// [`reference`] started, not waited for: the NumPy reference takes ~15 s a run in the cavity
/// test, several of them run side by side on the cores while ours run.
fn spawn_reference(args: &[&str]) -> std::process::Child {
    let script = format!("{ROOT}/tools/workspace-ref/workspace_ref.py");
    Command::new(python())
        .arg(script)
        .args(args)
        .current_dir(ROOT)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// The results of a [`spawn_reference`] run, which must have succeeded.
fn reference_results(child: std::process::Child, args: &[&str]) -> Vec<Value> {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "workspace_ref.py {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    results(&out)
}

fn assert_same(ours: &[Value], theirs: &[Value]) {
    assert_eq!(ours.len(), theirs.len());
    for (a, b) in ours.iter().zip(theirs) {
        assert_eq!(a, b, "ours (left) vs the independent reference (right)");
    }
}

/// The conventions' reference counts of the two-unit arm (large + medium, no tool, r = 0.03),
/// 30 000 samples per mode, seed 20240607, in every two-unit scene.
#[test]
fn two_unit_reference_counts_match_the_independent_implementation() {
    let scenes = "free,tunnel,table";
    let ours = results(&run(Command::new(env!("CARGO_BIN_EXE_pbt")).args([
        "workspace",
        "--scene",
        scenes,
        "--modes",
        "PP,PB,BP,BB",
        "--json",
    ])));
    assert_same(&ours, &reference(&["--scene", scenes]));
    // What the paper's Fig. 8C claims, in numbers: in the tunnel BB's workspace falls apart
    // into more pieces than BP's, and BP reaches the passage under the ceiling.
    let row = |m: &str| {
        ours.iter()
            .find(|r| r["scene"] == "tunnel" && r["mode"] == m)
            .unwrap()
    };
    assert!(row("BB")["components"].as_u64() > row("BP")["components"].as_u64());
    assert!(row("BP")["regions"]["passage"].as_u64().unwrap() > 0);
}

/// UR5 + one small unit in both cavities: uniform and the three focused samplings, the unit's
/// modes and the host alone.
#[test]
fn cavity_reference_counts_match_the_independent_implementation() {
    let samplings = [
        ("uniform", None),
        ("focused:over_gap", Some("over_gap")),
        ("focused:over_gap_tilted", Some("over_gap_tilted")),
        ("focused:into_mouth", Some("into_mouth")),
    ];
    let reference_args = |theirs: Option<&'static str>| {
        let mut args = vec!["--arm", "ur5", "--scene", "cavity_open,cavity_compact"];
        args.extend(["--modes", "P,B,host"]);
        if let Some(f) = theirs {
            args.extend(["--focused", f]);
        }
        args
    };
    let references: Vec<_> = samplings
        .iter()
        .map(|(_, theirs)| spawn_reference(&reference_args(*theirs)))
        .collect();
    for ((ours_sampling, theirs), reference) in samplings.into_iter().zip(references) {
        let ours = results(&run(Command::new(env!("CARGO_BIN_EXE_pbt")).args([
            "workspace",
            "--config",
            "configs/pbt_wrist_ur5.toml",
            "--tool-offset",
            "0",
            "--scene",
            "cavity_open,cavity_compact",
            "--modes",
            "P,B,host",
            "--sampling",
            ours_sampling,
            "--json",
        ])));
        let args = reference_args(theirs);
        assert_same(&ours, &reference_results(reference, &args));
        if ours_sampling == "focused:over_gap" {
            // Over the gap, only the bending wrist gets into the cavity (Fig. 8E).
            for r in &ours {
                let inside = r["regions"]["cavity"].as_u64().unwrap();
                assert_eq!(inside > 0, r["mode"] == "B", "{r}");
            }
        }
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let args = |t: &'static str| {
        [
            "workspace",
            "--scene",
            "table",
            "--samples",
            "5000",
            "--threads",
            t,
            "--json",
        ]
    };
    let one = pbt(&args("1"));
    let three = pbt(&args("3"));
    assert!(one.status.success() && three.status.success());
    assert_eq!(one.stdout, three.stdout);
    assert_eq!(results(&one).len(), 4);
}

#[test]
fn pictures_are_written_as_png_and_rerun() {
    let dir = std::env::temp_dir().join(format!("pbt-ws-pictures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rrd = dir.join("tunnel.rrd");
    let out = pbt(&[
        "workspace",
        "--scene",
        "tunnel",
        "--modes",
        "BP,BB",
        "--samples",
        "4000",
        "--png",
        dir.to_str().unwrap(),
        "--rerun",
        &format!("save:{}", rrd.display()),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stats = results(&out);
    for r in &stats {
        let png = dir.join(format!("tunnel_{}.png", r["mode"].as_str().unwrap()));
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", png.display());
        // IHDR: width and height, big-endian, right after the signature and chunk header.
        let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
        assert_eq!((w, h), (1500, 560));
    }
    let script = format!("{ROOT}/tools/workspace-ref/check_points_rrd.py");
    let read = run(Command::new(python()).arg(script).arg(&rrd));
    let back: Value = serde_json::from_slice(&read.stdout).unwrap();
    for r in &stats {
        let key = format!("tunnel/{}", r["mode"].as_str().unwrap());
        assert_eq!(back["clouds"][&key], r["n_free"], "{key}: {back}");
    }
    assert_eq!(
        back["obstacles"]["tunnel"],
        serde_json::json!(["floor", "wall +y", "wall -y", "ceiling"])
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_requests_say_what_is_wrong() {
    let err = |args: &[&str]| {
        let out = pbt(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = err(&[
        "workspace",
        "--scene",
        "cavity_open",
        "--sampling",
        "focused:nowhere",
    ]);
    assert!(
        e.contains("no nominal configuration `nowhere`") && e.contains("over_gap"),
        "{e}"
    );
    let e = err(&["workspace", "--modes", "PPB"]);
    assert!(e.contains("2 PBT unit(s)"), "{e}");
    let e = err(&["workspace", "--modes", "host"]);
    assert!(e.contains("has no host arm"), "{e}");
    let e = err(&["workspace", "--scene", "attic"]);
    assert!(e.contains("no reference scene `attic`"), "{e}");
    let e = err(&["workspace", "--prismatic-model", "bellows"]);
    assert!(e.contains("`axis` or `rhombus`"), "{e}");
}

#[test]
fn ik_with_a_scene_keeps_clear_or_names_the_obstacle() {
    // Over the table's front wall (top at 0.30) and down behind it: only BB gets there.
    let out = pbt(&[
        "ik",
        "--scene",
        "table",
        "--modes",
        "any",
        "--target",
        "0.293,0.023,0.309",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let sols = v["solutions"].as_array().unwrap();
    assert!(!sols.is_empty());
    for s in sols {
        assert_eq!(s["modes"], "BB", "{s}");
        let c = s["clearance"].as_f64().unwrap();
        assert!(c > 0.0 && s["residual_m"].as_f64().unwrap() < 1e-9, "{s}");
        // The clearance is the smallest of the pieces' gaps (unit 1's motor over the table).
        let gaps: Vec<f64> = s["gaps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| g.as_f64().unwrap())
            .collect();
        assert!(
            (gaps[0] - c).abs() < 1e-12 && gaps.windows(2).all(|w| w[0] <= w[1]),
            "{s}"
        );
        // Re-checked through `pbt fk`: the tool point is on the target.
        let q: Vec<String> = s["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.to_string())
            .collect();
        let fk = pbt(&["fk", "--modes", "BB", "--q", &q.join(","), "--json"]);
        let ee: Vec<f64> = serde_json::from_slice::<Value>(&fk.stdout).unwrap()["ee"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let d =
            ((ee[0] - 0.293).powi(2) + (ee[1] - 0.023).powi(2) + (ee[2] - 0.309).powi(2)).sqrt();
        assert!(d < 1e-9, "{ee:?}");
    }
    // Through the wall at mid height: reachable in free space, blocked here, and said so.
    let out = pbt(&[
        "ik",
        "--scene",
        "table",
        "--modes",
        "any",
        "--target",
        "0.3,0,0.2",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("every branch collides with `front wall`"), "{e}");
    assert!(pbt(&["ik", "--modes", "any", "--target", "0.3,0,0.2"])
        .status
        .success());
}

#[test]
fn ik_into_the_cavity_starts_from_the_scenes_nominal_poses() {
    // Into the open box through its mouth: the UR5 must take a pose like `into_mouth`.
    let out = pbt(&[
        "ik",
        "-c",
        "configs/pbt_wrist_ur5.toml",
        "--scene",
        "cavity_open",
        "--modes",
        "B",
        "--target",
        "0.5,0,0.1",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &v["solutions"][0];
    assert!(s["clearance"].as_f64().unwrap() > 0.0, "{s}");
    let q: Vec<String> = s["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.to_string())
        .collect();
    let fk = pbt(&[
        "fk",
        "-c",
        "configs/pbt_wrist_ur5.toml",
        "--modes",
        "B",
        "--q",
        &q.join(","),
        "--json",
    ]);
    let ee: Value = serde_json::from_slice(&fk.stdout).unwrap();
    for (k, want) in [0.5, 0.0, 0.1].iter().enumerate() {
        assert!((ee["ee"][k].as_f64().unwrap() - want).abs() < 1e-5, "{ee}");
    }
    // The tool point is inside the cavity region.
    assert!(ee["ee"][0].as_f64().unwrap() > 0.36);
}
