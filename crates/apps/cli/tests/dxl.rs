//! `pbt dxl` as a user runs it: decode and encode the manual's packets, and ROBOTIS' official
//! Dynamixel SDK (`dynamixel-sdk` 4.1.0, an outside client) driving `pbt dxl sim` on a
//! pseudo-terminal — ping, model number, present position, torque enable, goal position and the
//! servo getting there, a data-limit error, GroupSyncWrite and GroupSyncRead of two servos.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

const PBT: &str = env!("CARGO_BIN_EXE_pbt");

fn python() -> String {
    std::env::var("PBT_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

#[test]
fn decode_and_encode_the_manuals_packets() {
    let out = Command::new(PBT)
        .args(["dxl", "decode", "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{said}");
    assert_eq!(said.trim(), "status from 1: error None, params [06 04 26]");
    let out = Command::new(PBT)
        .args(["dxl", "encode", "read", "132", "4", "--id", "1"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"
    );
    // A broken CRC is a clear error.
    let out = Command::new(PBT)
        .args(["dxl", "decode", "FF FF FD 00 01 03 00 01 19 4F"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("CRC 0x4f19 received, 0x4e19 computed"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_official_sdk_drives_simulated_servos_on_a_pseudo_terminal() {
    let link = std::env::temp_dir().join(format!("pbt-dxl-{}", std::process::id()));
    let mut sim = Command::new(PBT)
        .args([
            "dxl",
            "sim",
            "--servos",
            "2",
            "--seconds",
            "60",
            "--port-link",
        ])
        .arg(&link)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sim.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.contains("2 xm430-w350 servo(s), IDs 1–2"), "{first}");
    let out = Command::new(python())
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/dxl_sdk.py"))
        .arg(&link)
        .output()
        .expect("python3 with dynamixel-sdk==4.1.0 (tools/requirements.txt)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // (value, COMM_SUCCESS = 0, error byte 0).
    assert_eq!(v["ping"], serde_json::json!([1020, 0, 0]), "{v}");
    assert_eq!(v["model_number"], serde_json::json!([1020, 0, 0]), "{v}");
    assert_eq!(v["present"], serde_json::json!([2048, 0, 0]), "{v}");
    assert_eq!(v["torque"], serde_json::json!([0, 0]), "{v}");
    assert_eq!(v["reached"], serde_json::json!([3000, 0, 0]), "{v}");
    assert_eq!(
        v["too_far"],
        serde_json::json!([0, 6]),
        "data limit error: {v}"
    );
    assert_eq!(v["sync_write"], 0, "{v}");
    assert_eq!(v["sync_read"], serde_json::json!([0, 1500, 2500]), "{v}");
    // SIGTERM ends it in order: the link goes, the count is printed.
    // SAFETY: signalling our own child.
    #[allow(unsafe_code)]
    unsafe {
        libc::kill(sim.id() as i32, libc::SIGTERM);
    }
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = sim.wait().unwrap();
    assert!(status.success(), "{rest:?}");
    assert!(
        rest.iter()
            .any(|l| l.contains("instruction packet(s) handled")),
        "{rest:?}"
    );
    std::thread::sleep(Duration::from_millis(50));
    assert!(!link.exists(), "the link is removed");
}
