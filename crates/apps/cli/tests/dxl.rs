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
    // Our own client on the same terminal: scan, read and write by item name or address.
    let pbt = |args: &[&str]| {
        let out = Command::new(PBT)
            .arg("dxl")
            .args(args)
            .args(["--port", link.to_str().unwrap()])
            .output()
            .unwrap();
        (
            out.status.success(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        )
    };
    let (ok, said) = pbt(&["scan", "--baud", "57600"]);
    assert!(ok, "{said}");
    assert!(
        said.contains("57600 baud: ID 1 model 1020 (XM430-W350) firmware 46")
            && said.contains("57600 baud: ID 2 model 1020"),
        "{said}"
    );
    let (ok, said) = pbt(&["read", "--id", "2", "present_position"]);
    assert!(
        ok && said.contains("Present Position = 2500 (3.8350 rad)"),
        "{said}"
    );
    let (ok, said) = pbt(&["write", "--id", "2", "116", "9000"]);
    assert!(
        !ok && said.contains("ID 2 answered WRITE with Some(DataLimit)"),
        "{said}"
    );
    let (ok, said) = pbt(&["read", "--id", "9", "132"]);
    assert!(!ok && said.contains("ID 9 did not answer PING"), "{said}");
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
