//! The `pbt-can` binary: decode, encode, and a simulated bus served to another process that a
//! driver drives through `interface = "sim:PATH"`.

use pbt_plugin_myactuator_can::config::{DriveKind, DriverConfig};
use pbt_plugin_myactuator_can::driver::{open_transport, ModuleCommand, ModuleDriver, Setpoint};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn pbt_can() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pbt-can"))
}

#[test]
fn encode_prints_the_cansend_frame() {
    let out = pbt_can()
        .args([
            "encode", "position", "--id", "1", "--deg", "360", "--dps", "500",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        "141#A400F401A08C0000\n"
    );
    let out = pbt_can()
        .args(["encode", "torque", "--id", "1", "--amps", "400"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("iq_a = 400 is outside"), "{err}");
}

#[test]
fn decode_reads_candump_from_stdin() {
    let mut child = pbt_can()
        .arg("decode")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"(1700000000.123456) can0 141#A400F401A08C0000\n  can0  241   [8]  A4 32 64 00 F4 01 2D 00\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let t = String::from_utf8(out.stdout).unwrap();
    assert!(
        t.contains("request → motor 1: 0xA4 position: angle 360.00°, max speed 500 °/s"),
        "{t}"
    );
    assert!(t.contains("reply ← motor 1: 0xA4 position: temperature 50 °C, current 1.00 A, speed 500 °/s, angle 45°"), "{t}");
    // An undecodable frame: everything is printed, and the exit code says so.
    let out = pbt_can()
        .args(["decode", "141#A4", "241#9A320001E5010400"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let t = String::from_utf8(out.stdout).unwrap();
    assert!(
        t.contains("invalid: 1 data bytes") && t.contains("low voltage"),
        "{t}"
    );
}

/// Real time across processes on a shared 2-core machine: generous timeouts (this tests the
/// protocol path, not the timing).
const MODULE: &str = r#"
interface = "sim"
reply_timeout_ms = 500
comm_watchdog_ms = 5000
[drives.base]
gear_ratio = 1.0
motors = [{ id = 6, model = "X6-40" }]
[drives.linear]
gear_ratio = 1.5
motors = [{ id = 7, model = "X4-24" }]
[drives.bending]
gear_ratio = 2.0
motors = [{ id = 8, model = "X4-24" }]
"#;

/// Kills the child on every exit path.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_driver_in_this_process_drives_motors_simulated_in_another() {
    let dir = std::env::temp_dir().join(format!("pbt-can-xproc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg_file = dir.join("module.toml");
    std::fs::write(&cfg_file, MODULE).unwrap();
    let socket = dir.join("bus.sock");
    let mut child = Child(
        pbt_can()
            .args(["sim-bus", "--socket"])
            .arg(&socket)
            .arg("--config")
            .arg(&cfg_file)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(child.0.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.contains("simulated bus with 3 motors"), "{line}");

    let text = MODULE.replace(
        "interface = \"sim\"",
        &format!("interface = \"sim:{}\"", socket.display()),
    );
    let cfg = DriverConfig::parse(&text).unwrap();
    let mut d = ModuleDriver::configure(cfg.clone(), open_transport(&cfg).unwrap()).unwrap();
    assert_eq!(d.state().motors[1].model.text(), "X4S2V4");
    d.activate().unwrap();
    let cmd = ModuleCommand::joints(
        &cfg,
        &[(
            DriveKind::Base,
            Setpoint::Position {
                position_rad: 0.1,
                max_velocity_rad_s: 1.0,
                max_torque_nm: 0.0,
            },
        )],
    );
    // A watchdog on the wait, never a maximum time.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut worst = Duration::ZERO;
    while (d.state().drives[0].position_rad - 0.1).abs() > 1e-3 {
        assert!(
            Instant::now() < deadline,
            "no convergence: {:?}",
            d.state().drives[0]
        );
        let t0 = Instant::now();
        d.cycle(&cmd).unwrap();
        worst = worst.max(t0.elapsed());
    }
    eprintln!("slowest cross-process cycle: {worst:?}");
    eprintln!("stats before deactivate: {:?}", d.state().stats);
    let r = d.deactivate(true);
    eprintln!("stats after: {:?}", d.state().stats);
    r.unwrap();
    drop(d);
    drop(child);
    let _ = std::fs::remove_dir_all(&dir);
}
