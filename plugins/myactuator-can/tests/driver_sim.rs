//! The driver's whole protocol path against simulated motors on a simulated bus (virtual time):
//! configure, activate, position / speed / torque control of a two-unit arm, a motor that stops
//! answering, a motor raising over-temperature, a paired motor disagreeing, the clutch, and
//! deactivate.

use pbt_myactuator_protocol::{
    decode, Command, ErrorFlags, FirmwareDate, Message, MotorId, PidIndex, PidLayout, Request,
};
use pbt_plugin_myactuator_can::config::{DriveKind, DriverConfig};
use pbt_plugin_myactuator_can::driver::{
    open_transport, sim_bus_for, ClutchRequest, ClutchState, DriverError, FaultReason,
    ModuleCommand, ModuleDriver, Phase, Setpoint,
};
use pbt_plugin_myactuator_can::sim::{SimBus, SimClock, SimMode, SimMotorSpec, SimTransport};
use std::time::Duration;

/// Unit 1 of the paper's arm: a large unit, 5 motors, the clutch on an IO node.
const LARGE: &str = r#"
interface = "sim"
reply_timeout_ms = 10
comm_watchdog_ms = 100
[drives.base]
gear_ratio = 1.0
motors = [{ id = 1, model = "X6-40" }]
[drives.linear]
gear_ratio = 1.5
motors = [{ id = 2, model = "X6-40" }, { id = 3, model = "X6-40", direction = -1, zero_offset_deg = 12.5 }]
[drives.bending]
gear_ratio = 2.0
motors = [{ id = 4, model = "X4-24" }, { id = 5, model = "X4-24", direction = -1 }]
[clutch]
kind = "io-node"
request_id = 0x301
channel = 0
"#;

/// Unit 2: a medium unit, one motor per drive, on its own bus.
const MEDIUM: &str = r#"
interface = "sim"
[drives.base]
gear_ratio = 1.0
motors = [{ id = 6, model = "X6-40" }]
[drives.linear]
gear_ratio = 1.5
motors = [{ id = 7, model = "X4-24" }]
[drives.bending]
gear_ratio = 2.0
motors = [{ id = 8, model = "X4-24" }]
[clutch]
kind = "io-node"
request_id = 0x302
"#;

const PERIOD: Duration = Duration::from_millis(4);

fn cfg(text: &str) -> DriverConfig {
    DriverConfig::parse(text).unwrap()
}

fn setup(text: &str) -> (SimBus, ModuleDriver<SimTransport>) {
    let c = cfg(text);
    let bus = sim_bus_for(&c, SimClock::virtual_time());
    let d = ModuleDriver::configure(c, bus.transport()).unwrap();
    (bus, d)
}

fn active(text: &str) -> (SimBus, ModuleDriver<SimTransport>) {
    let (bus, mut d) = setup(text);
    d.activate().unwrap();
    (bus, d)
}

/// The host's loop: write, let a period pass, read; `n` times or until an error.
fn run(
    bus: &SimBus,
    d: &mut ModuleDriver<SimTransport>,
    cmd: &ModuleCommand,
    n: usize,
) -> Result<(), DriverError> {
    for _ in 0..n {
        d.write(cmd)?;
        bus.advance(PERIOD);
        d.read()?;
    }
    Ok(())
}

fn angle(bus: &SimBus, id: u8) -> f64 {
    bus.motor(id, |m| m.angle_deg()).unwrap()
}

fn drive(d: &ModuleDriver<SimTransport>, kind: DriveKind) -> f64 {
    d.state()
        .drives
        .iter()
        .find(|s| s.kind == kind)
        .unwrap()
        .position_rad
}

#[test]
fn configure_reads_identity_and_picks_each_motors_pid_layout() {
    let (_bus, d) = setup(LARGE);
    let s = d.state();
    assert_eq!(d.phase(), Phase::Inactive);
    assert_eq!(s.motors.len(), 5);
    assert_eq!(s.motors[0].model.text(), "X6S2V3");
    assert_eq!(s.motors[0].firmware, FirmwareDate(20211110));
    assert_eq!(s.motors[0].pid_layout, Some(PidLayout::V3));
    assert_eq!(s.motors[3].model.text(), "X4S2V4");
    assert_eq!(s.motors[3].pid_layout, Some(PidLayout::V4));
    assert_eq!(s.motors[0].pid.len(), 6, "V3: six gains in one frame");
    assert_eq!(s.motors[3].pid.len(), 9, "V4: nine gains, one frame each");
    assert_eq!(s.motors[2].label.to_string(), "motor 3 (linear 2/2)");
    // The zero offset makes motor 3 (at wire angle 12.5°) read zero.
    assert!(s.motors[2].position_rad.abs() < 1e-9);
    assert_eq!(s.motors[0].voltage_v, Some(48.0));
}

#[test]
fn configure_writes_pid_gains_in_each_motors_layout() {
    let (bus, _d) = setup(&format!("{LARGE}\n[pid]\nspeed_kp = 60\n"));
    assert_eq!(bus.motor(1, |m| m.pid_v3().speed_kp), Some(60));
    assert_eq!(
        bus.motor(1, |m| m.pid_v3().current_kp),
        Some(100),
        "other V3 gains kept"
    );
    assert_eq!(bus.motor(4, |m| m.pid_v4(PidIndex::SpeedKp)), Some(60.0));
}

#[test]
fn configure_refuses_pid_gains_when_the_layout_is_unknown() {
    let c = cfg(&format!("{LARGE}\n[pid]\nspeed_kp = 60\n"));
    let bus = sim_bus_for(&c, SimClock::virtual_time());
    let id4 = MotorId::new(4).unwrap();
    bus.add_motor(SimMotorSpec {
        firmware: FirmwareDate(20221001),
        ..SimMotorSpec::x4_24(id4)
    });
    let e = ModuleDriver::configure(c.clone(), bus.transport())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("motor 4 (bending 1/2)") && e.contains("2022-10-01") && e.contains("pid_layout"),
        "{e}"
    );
    // Nothing was written to it.
    assert_eq!(bus.motor(4, |m| m.pid_v4(PidIndex::SpeedKp)), Some(0.3));
    // Without [pid] the same motor is fine: its gains are simply not read.
    let mut no_pid = c;
    no_pid.pid.clear();
    let d = ModuleDriver::configure(no_pid, bus.transport()).unwrap();
    assert_eq!(d.state().motors[3].pid_layout, None);
    // KD gains do not exist on V3 firmware.
    let c = cfg(&format!("{LARGE}\n[pid]\nspeed_kd = 1\n"));
    let bus = sim_bus_for(&c, SimClock::virtual_time());
    let e = ModuleDriver::configure(c, bus.transport())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no KD gains"), "{e}");
}

#[test]
fn configure_fails_clearly_when_a_motor_is_missing() {
    let c = cfg(LARGE);
    let bus = sim_bus_for(&c, SimClock::virtual_time());
    bus.motor(5, |m| m.set_silent(true));
    let e = ModuleDriver::configure(c, bus.transport()).unwrap_err();
    assert!(matches!(e, DriverError::NoReply { .. }), "{e}");
    let s = e.to_string();
    assert!(s.starts_with("configure: no reply within 10.0 ms"), "{s}");
    assert!(s.contains("0xB5 model to motor 5 (bending 2/2)"), "{s}");
}

#[test]
fn activate_arms_the_watchdog_holds_and_releases_the_brakes() {
    let (bus, mut d) = setup(LARGE);
    for id in 1..=5 {
        assert_eq!(
            bus.motor(id, |m| m.brake_released()),
            Some(false),
            "locked at power-on"
        );
    }
    d.activate().unwrap();
    assert_eq!(d.phase(), Phase::Active);
    for id in 1..=5 {
        bus.motor(id, |m| {
            assert_eq!(m.watchdog_ms(), 100);
            assert!(m.brake_released());
            assert!(matches!(m.mode(), SimMode::Position { .. }), "holding");
        });
    }
    // A dead PC: nothing more is sent. The motors stop themselves and brake.
    bus.advance(Duration::from_millis(150));
    for id in 1..=5 {
        bus.motor(id, |m| {
            assert!(m.watchdog_tripped(), "motor {id}");
            assert!(!m.brake_released());
            assert_eq!(m.mode(), SimMode::Off);
        });
    }
}

#[test]
fn a_driver_silent_longer_than_the_watchdog_faults_instead_of_commanding_braked_motors() {
    let (bus, mut d) = active(LARGE);
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 10).unwrap();
    // 90 ms without a cycle: the motors' 100 ms watchdog has not fired.
    bus.advance(Duration::from_millis(90));
    run(&bus, &mut d, &hold, 10).unwrap();
    bus.motor(4, |m| assert!(!m.watchdog_tripped() && m.brake_released()));
    // 150 ms: they have turned off and braked; going on as if they followed would leave the
    // joint where it was with no word (the bend never happens).
    bus.advance(Duration::from_millis(150));
    bus.motor(4, |m| assert!(m.watchdog_tripped() && !m.brake_released()));
    let e = d.write(&hold).unwrap_err();
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    assert!(
        matches!(f.reason, FaultReason::Silent { gap, watchdog }
            if watchdog == Duration::from_millis(100) && gap >= Duration::from_millis(150)),
        "{f:?}"
    );
    assert!(
        e.to_string().contains(
            "the driver sent nothing for 154.0 ms, longer than the motors' comm-loss watchdog (100 ms)"
        ),
        "{e}"
    );
    assert_eq!(d.phase(), Phase::Fault);
    // Recovery re-arms the watchdog and releases the brakes again.
    d.recover().unwrap();
    d.activate().unwrap();
    bus.motor(4, |m| assert!(!m.watchdog_tripped() && m.brake_released()));
    run(&bus, &mut d, &hold, 10).unwrap();
}

#[test]
fn a_motor_that_locks_its_brake_by_itself_faults_the_module() {
    let (bus, mut d) = active(LARGE);
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 5).unwrap();
    // Motor 5's brake locks (its supply dropped) while the driver goes on.
    let now = bus.now();
    bus.motor(5, |m| m.handle(now, &Request::BrakeLock));
    let mut n = 0;
    let e = loop {
        n += 1;
        match run(&bus, &mut d, &hold, 1) {
            Ok(()) => assert!(n <= 11, "no fault after {n} cycles"),
            Err(e) => break e,
        }
    };
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    assert!(
        matches!(f.reason, FaultReason::BrakeLocked { motor } if motor.id.get() == 5),
        "{f:?}"
    );
    assert!(
        e.to_string().contains(
            "motor 5 (bending 2/2) reports its brake locked although the driver released it"
        ),
        "{e}"
    );
}

#[test]
fn a_cycle_sends_every_request_before_any_reply_and_pairs_back_to_back() {
    let (bus, mut d) = active(LARGE);
    bus.clear_sent_frames();
    let t0 = bus.now();
    let c = d.config().clone();
    let cmd = ModuleCommand::joints(
        &c,
        &[(
            DriveKind::Linear,
            Setpoint::Position {
                position_rad: 0.2,
                max_velocity_rad_s: 0.0,
                max_torque_nm: 0.0,
            },
        )],
    );
    d.cycle(&cmd).unwrap();
    let sent = bus.sent_frames();
    assert!(
        sent.iter().all(|(t, _)| *t == t0),
        "all sent at once, none after a reply"
    );
    let decoded: Vec<(u16, Command)> = sent
        .iter()
        .map(|(_, f)| match decode(f).unwrap() {
            Message::Request { request, .. } => (f.id(), request.command()),
            m => panic!("{m:?}"),
        })
        .collect();
    // Commands first (the linear pair 0x142/0x143 adjacent), then the angles, then status.
    assert_eq!(
        &decoded[..5],
        &[
            (0x141, Command::ReadStatus2),
            (0x142, Command::Position),
            (0x143, Command::Position),
            (0x144, Command::ReadStatus2),
            (0x145, Command::ReadStatus2),
        ]
    );
    assert!(decoded[5..10]
        .iter()
        .all(|(_, c)| *c == Command::ReadMultiTurnAngle));
    // The whole cycle took about one reply latency plus the bus time of its frames, far from
    // the 5 × 2 × 2.25 ms of waiting for each reply in turn.
    let took = bus.now() - t0;
    assert!(
        took > Duration::from_millis(2) && took < Duration::from_millis(6),
        "{took:?}"
    );
    // Both linear motors got the same joint target (motor 3 mirrored around its zero offset).
    let target = |id| match bus.motor(id, |m| m.mode()).unwrap() {
        SimMode::Position { target_deg, .. } => target_deg,
        m => panic!("{m:?}"),
    };
    let out = (0.2f64 * 1.5).to_degrees();
    assert!((target(2) - out).abs() < 0.01);
    assert!((target(3) - (12.5 - out)).abs() < 0.01);
}

#[test]
fn position_control_of_a_two_unit_arm() {
    let (bus1, mut u1) = active(LARGE);
    let (bus2, mut u2) = active(MEDIUM);
    let pos = |q: f64| Setpoint::Position {
        position_rad: q,
        max_velocity_rad_s: 0.0,
        max_torque_nm: 0.0,
    };
    let mut c1 = ModuleCommand::joints(
        u1.config(),
        &[(DriveKind::Base, pos(0.3)), (DriveKind::Linear, pos(0.6))],
    );
    c1.clutch = ClutchRequest::Release;
    let mut c2 = ModuleCommand::joints(
        u2.config(),
        &[(DriveKind::Base, pos(-0.2)), (DriveKind::Bending, pos(0.4))],
    );
    c2.clutch = ClutchRequest::Engage;
    for _ in 0..300 {
        u1.write(&c1).unwrap();
        u2.write(&c2).unwrap();
        bus1.advance(PERIOD);
        bus2.advance(PERIOD);
        u1.read().unwrap();
        u2.read().unwrap();
    }
    let close = |a: f64, b: f64| (a - b).abs() < 2e-3;
    assert!(
        close(drive(&u1, DriveKind::Base), 0.3),
        "{}",
        drive(&u1, DriveKind::Base)
    );
    assert!(
        close(drive(&u1, DriveKind::Linear), 0.6),
        "{}",
        drive(&u1, DriveKind::Linear)
    );
    assert!(close(drive(&u2, DriveKind::Base), -0.2));
    assert!(close(drive(&u2, DriveKind::Bending), 0.4));
    // On the wire: motor 2 at +0.9 rad of output, motor 3 mirrored around 12.5°.
    assert!((angle(&bus1, 2) - 0.9f64.to_degrees()).abs() < 0.1);
    assert!((angle(&bus1, 3) - (12.5 - 0.9f64.to_degrees())).abs() < 0.1);
    assert!((angle(&bus2, 8) - 0.8f64.to_degrees()).abs() < 0.1);
    assert_eq!(u1.state().clutch, ClutchState::Released);
    assert_eq!(u2.state().clutch, ClutchState::Engaged);
    assert_eq!(bus2.io_output(0x302, 0), Some(true));
    assert!(u1.state().drives[1].disagreement_rad < 1e-3);
    let stats = u1.state().stats;
    assert_eq!(stats.invalid, 0);
    assert!(stats.replies > 3000, "{stats:?}");
}

#[test]
fn speed_control() {
    let (bus, mut d) = active(LARGE);
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Base,
            Setpoint::Velocity {
                velocity_rad_s: 0.5,
            },
        )],
    );
    run(&bus, &mut d, &cmd, 250).unwrap();
    let s = d.state();
    let q = drive(&d, DriveKind::Base);
    assert!((q - 0.5).abs() < 0.03, "1 s at 0.5 rad/s: {q}");
    assert!(
        (s.drives[0].velocity_rad_s - 0.5).abs() < 0.02,
        "{}",
        s.drives[0].velocity_rad_s
    );
    match bus.motor(1, |m| m.mode()).unwrap() {
        SimMode::Speed { target_dps } => assert!((target_dps - 0.5f64.to_degrees()).abs() < 0.01),
        m => panic!("{m:?}"),
    }
}

#[test]
fn torque_control_shares_the_torque_over_a_pair() {
    let (bus, mut d) = active(LARGE);
    // 3.8 N·m at the bending joint: 3.8 / 2 (gear) / 2 (motors) = 0.95 N·m each = 0.5 A at 1.9 N·m/A.
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(DriveKind::Bending, Setpoint::Torque { torque_nm: 3.8 })],
    );
    run(&bus, &mut d, &cmd, 5).unwrap();
    assert_eq!(
        bus.motor(4, |m| m.mode()),
        Some(SimMode::Torque { iq_a: 0.5 })
    );
    assert_eq!(
        bus.motor(5, |m| m.mode()),
        Some(SimMode::Torque { iq_a: -0.5 }),
        "mirrored motor"
    );
    let t = d.state().drives[2].torque_nm;
    assert!((t - 3.8).abs() < 1e-9, "{t}");
}

#[test]
fn a_motor_that_stops_answering_faults_the_module() {
    let (bus, mut d) = active(LARGE);
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 10).unwrap();
    bus.motor(3, |m| m.set_silent(true));
    let e = run(&bus, &mut d, &hold, 10).unwrap_err();
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    assert!(
        matches!(f.reason, FaultReason::NoReply { motor, .. } if motor.id.get() == 3),
        "{f:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with(
            "module fault: motor 3 (linear 2/2) did not answer 0x9C status 2 within 10.0 ms"
        ),
        "{msg}"
    );
    assert_eq!(d.phase(), Phase::Fault);
    assert_eq!(d.state().fault.as_ref(), Some(f));
    // The others hold where they were.
    let here = angle(&bus, 2);
    assert!(
        matches!(bus.motor(2, |m| m.mode()), Some(SimMode::Position { target_deg, .. }) if (target_deg - here).abs() < 0.01)
    );
    // Commands are refused; reads go on.
    let go = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Base,
            Setpoint::Velocity {
                velocity_rad_s: 1.0,
            },
        )],
    );
    assert!(matches!(d.write(&go), Err(DriverError::Fault(_))));
    assert!(!matches!(
        bus.motor(1, |m| m.mode()),
        Some(SimMode::Speed { .. })
    ));
    // Recovery needs the motor back.
    let e = d.recover().unwrap_err();
    assert!(e.to_string().contains("motor 3 (linear 2/2)"), "{e}");
    bus.motor(3, |m| m.set_silent(false));
    d.recover().unwrap();
    assert_eq!(d.phase(), Phase::Inactive);
    d.activate().unwrap();
    run(&bus, &mut d, &hold, 10).unwrap();
}

#[test]
fn a_motor_hotter_than_the_limit_faults_the_module() {
    let (bus, mut d) = active(LARGE);
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 5).unwrap();
    // 83 °C: under the motor's own limit (85), over the driver's (80).
    bus.motor(4, |m| m.set_temperature_c(83.0));
    let e = run(&bus, &mut d, &hold, 5).unwrap_err();
    assert!(
        e.to_string()
            .contains("motor 4 (bending 1/2) is at 83 °C, above max_temperature_c = 80 °C"),
        "{e}"
    );
}

#[test]
fn a_motor_raising_over_temperature_faults_the_module_with_the_flag_by_name() {
    let (bus, mut d) = active(&format!("max_temperature_c = 120\n{LARGE}"));
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 5).unwrap();
    bus.motor(4, |m| m.set_temperature_c(90.0));
    // Status 1 is read every 10 cycles per motor: the flag shows within 10 cycles.
    let mut n = 0;
    let e = loop {
        n += 1;
        match run(&bus, &mut d, &hold, 1) {
            Ok(()) => assert!(n <= 11, "no fault after {n} cycles"),
            Err(e) => break e,
        }
    };
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    assert!(
        matches!(f.reason, FaultReason::MotorError { flags, .. } if flags.contains(ErrorFlags::OVER_TEMPERATURE)),
        "{f:?}"
    );
    assert!(
        e.to_string()
            .contains("motor 4 (bending 1/2) reports over-temperature (error flags 0x1000)"),
        "{e}"
    );
    // Once cool, it recovers.
    assert!(d.recover().is_err());
    bus.motor(4, |m| m.set_temperature_c(40.0));
    d.recover().unwrap();
}

#[test]
fn a_position_command_over_its_torque_limit_faults_and_holds() {
    let go = |d: &ModuleDriver<SimTransport>, limit: f64| {
        ModuleCommand::joints(
            d.config(),
            &[(
                DriveKind::Base,
                Setpoint::Position {
                    position_rad: 0.5,
                    max_velocity_rad_s: 0.0,
                    max_torque_nm: limit,
                },
            )],
        )
    };
    // Free to move, the motor stays under a 20 N·m limit and gets there.
    let (bus, mut d) = active(LARGE);
    let c = go(&d, 20.0);
    run(&bus, &mut d, &c, 300).unwrap();
    assert!((drive(&d, DriveKind::Base) - 0.5).abs() < 0.01);
    // Blocked, it pushes with all it has: without a limit nothing stops it…
    let (bus, mut d) = active(LARGE);
    bus.motor(1, |m| m.set_jammed(true));
    let c = go(&d, 0.0);
    run(&bus, &mut d, &c, 100).unwrap();
    let pushing = d.state().motors[0].torque_nm.abs();
    assert!(pushing > 3.3, "the jammed motor pushes with {pushing} N·m");
    // …with a 3 N·m limit (0xA4 cannot carry it) the driver faults and holds it.
    let (bus, mut d) = active(LARGE);
    bus.motor(1, |m| m.set_jammed(true));
    let c = go(&d, 3.0);
    let e = run(&bus, &mut d, &c, 100).unwrap_err();
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    let FaultReason::TorqueLimit {
        motor,
        torque_nm,
        limit_nm,
    } = f.reason
    else {
        panic!("{f:?}")
    };
    assert_eq!(motor.id.get(), 1);
    assert!(torque_nm.abs() > 3.3 && limit_nm == 3.0, "{f:?}");
    assert!(e.to_string().contains("above its 3.00 N·m limit"), "{e}");
    // The fault action holds the motor where it is: the push ends.
    bus.motor(1, |m| m.set_jammed(false));
    for _ in 0..50 {
        let _ = d.write(&c);
        bus.advance(PERIOD);
        let _ = d.read();
    }
    let a1 = angle(&bus, 1);
    assert!(a1.abs() < 1.0, "held near 0°, not driven to 28.6°: {a1}");
}

#[test]
fn a_paired_motor_disagreeing_faults_the_module() {
    let (bus, mut d) = active(LARGE);
    bus.motor(3, |m| m.set_jammed(true));
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Linear,
            Setpoint::Position {
                position_rad: 0.8,
                max_velocity_rad_s: 0.0,
                max_torque_nm: 0.0,
            },
        )],
    );
    let e = run(&bus, &mut d, &cmd, 100).unwrap_err();
    let DriverError::Fault(f) = &e else {
        panic!("{e}")
    };
    let FaultReason::PairDisagreement {
        drive,
        motors,
        joint_rad,
        tolerance_rad,
    } = f.reason
    else {
        panic!("{f:?}")
    };
    assert_eq!(drive, DriveKind::Linear);
    assert_eq!([motors[0].id.get(), motors[1].id.get()], [2, 3]);
    let diff = (joint_rad[0] - joint_rad[1]).abs();
    assert!(
        diff > tolerance_rad && diff < 2.0 * tolerance_rad,
        "caught early: {diff}"
    );
    assert!(
        e.to_string()
            .contains("linear drive: motors 2 and 3 disagree by"),
        "{e}"
    );
    // Motor 2 was stopped where it was, well short of the target.
    let a2 = angle(&bus, 2);
    assert!(a2 < 10.0, "{a2}");
}

#[test]
fn an_encoder_jump_on_one_motor_of_a_pair_is_caught() {
    let (bus, mut d) = active(LARGE);
    let hold = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &hold, 5).unwrap();
    bus.motor(5, |m| m.inject_angle_offset(10.0));
    let e = run(&bus, &mut d, &hold, 3).unwrap_err();
    assert!(
        e.to_string()
            .contains("bending drive: motors 4 and 5 disagree by 5.00°"),
        "{e}"
    );
}

#[test]
fn clutch_on_an_io_node_and_on_a_gpio_line() {
    let (bus, mut d) = active(LARGE);
    let mut cmd = ModuleCommand::keep(d.config());
    cmd.clutch = ClutchRequest::Engage;
    d.write(&cmd).unwrap();
    assert_eq!(d.state().clutch, ClutchState::Switching { engage: true });
    bus.advance(PERIOD);
    d.read().unwrap();
    assert_eq!(d.state().clutch, ClutchState::Engaged);
    assert_eq!(bus.io_output(0x301, 0), Some(true));
    cmd.clutch = ClutchRequest::Release;
    run(&bus, &mut d, &cmd, 2).unwrap();
    assert_eq!(d.state().clutch, ClutchState::Released);
    assert_eq!(bus.io_output(0x301, 0), Some(false));
    // A dead IO node faults the module.
    bus.set_io_silent(0x301, true);
    cmd.clutch = ClutchRequest::Engage;
    let e = run(&bus, &mut d, &cmd, 5).unwrap_err();
    assert!(
        e.to_string()
            .contains("clutch IO node 0x301 did not answer"),
        "{e}"
    );

    // A GPIO line (a plain file here).
    let dir = std::env::temp_dir().join(format!("pbt-can-gpio-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let value = dir.join("value");
    let text = LARGE.replace(
        "kind = \"io-node\"\nrequest_id = 0x301\nchannel = 0",
        &format!(
            "kind = \"gpio\"\nvalue_path = {:?}\nactive_low = true",
            value.display().to_string()
        ),
    );
    let (bus, mut d) = active(&text);
    cmd.clutch = ClutchRequest::Engage;
    run(&bus, &mut d, &cmd, 1).unwrap();
    assert_eq!(
        std::fs::read_to_string(&value).unwrap(),
        "0\n",
        "active low"
    );
    assert_eq!(d.state().clutch, ClutchState::Engaged);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_clutch_with_a_sensor_reports_what_the_sensor_reads() {
    // Input 1 of the IO node senses the clutch; it takes 30 ms (the sim's default) to switch.
    let text = LARGE.replace("channel = 0", "channel = 0\nsense_channel = 1");
    let (bus, mut d) = active(&text);
    let mut cmd = ModuleCommand::keep(d.config());
    run(&bus, &mut d, &cmd, 2).unwrap();
    assert_eq!(d.state().clutch, ClutchState::Released);
    assert!(d.state().clutch_sensed);
    cmd.clutch = ClutchRequest::Engage;
    run(&bus, &mut d, &cmd, 2).unwrap();
    // The output switched at once, the clutch itself not yet: the sensor says released.
    assert_eq!(bus.io_output(0x301, 0), Some(true));
    assert_eq!(d.state().clutch, ClutchState::Released);
    run(&bus, &mut d, &cmd, 10).unwrap();
    assert_eq!(d.state().clutch, ClutchState::Engaged, "after 48 ms");
    assert_eq!(bus.io_clutch_engaged(0x301), Some(true));
    // A clutch that sticks: the output says released, the sensor keeps saying engaged (the
    // host's clutch timeout then latches a fault).
    bus.set_io_clutch_stuck(0x301, true);
    cmd.clutch = ClutchRequest::Release;
    run(&bus, &mut d, &cmd, 50).unwrap();
    assert_eq!(bus.io_output(0x301, 0), Some(false));
    assert_eq!(d.state().clutch, ClutchState::Engaged);
    // The sensor's node falls silent: a fault, not a stale reading.
    bus.set_io_silent(0x301, true);
    let e = run(&bus, &mut d, &cmd, 5).unwrap_err();
    assert!(
        e.to_string()
            .contains("clutch IO node 0x301 did not answer"),
        "{e}"
    );

    // Without a sensor the state is the commanded one, and not marked sensed.
    let (bus, mut d) = active(LARGE);
    run(&bus, &mut d, &cmd, 2).unwrap();
    assert!(!d.state().clutch_sensed);

    // A GPIO sensor line (a plain file here), active low.
    let dir = std::env::temp_dir().join(format!("pbt-can-sense-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (out, sense) = (dir.join("out"), dir.join("sense"));
    std::fs::write(&sense, "1\n").unwrap();
    let text = LARGE.replace(
        "kind = \"io-node\"\nrequest_id = 0x301\nchannel = 0",
        &format!(
            "kind = \"gpio\"\nvalue_path = {:?}\nsense_path = {:?}\nsense_active_low = true",
            out.display().to_string(),
            sense.display().to_string()
        ),
    );
    let (bus, mut d) = active(&text);
    cmd.clutch = ClutchRequest::Engage;
    run(&bus, &mut d, &cmd, 1).unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "1\n");
    assert_eq!(
        d.state().clutch,
        ClutchState::Released,
        "the sensor reads high: released"
    );
    std::fs::write(&sense, "0\n").unwrap();
    run(&bus, &mut d, &cmd, 1).unwrap();
    assert_eq!(d.state().clutch, ClutchState::Engaged);
    assert!(d.state().clutch_sensed);
    std::fs::write(&sense, "x\n").unwrap();
    let e = run(&bus, &mut d, &cmd, 1).unwrap_err();
    assert!(e.to_string().contains("clutch sensor"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn deactivate_locks_the_brakes_and_a_swap_out_leaves_the_motors_alone() {
    let (bus, mut d) = active(LARGE);
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Base,
            Setpoint::Velocity {
                velocity_rad_s: 0.2,
            },
        )],
    );
    run(&bus, &mut d, &cmd, 10).unwrap();
    bus.clear_sent_frames();
    d.deactivate(false).unwrap();
    assert!(bus.sent_frames().is_empty(), "a swap-out sends nothing");
    assert_eq!(bus.motor(1, |m| m.brake_released()), Some(true));

    let (bus, mut d) = active(LARGE);
    run(&bus, &mut d, &cmd, 10).unwrap();
    d.deactivate(true).unwrap();
    assert_eq!(d.phase(), Phase::Inactive);
    for id in 1..=5 {
        bus.motor(id, |m| {
            assert!(!m.brake_released(), "motor {id} braked");
            assert_eq!(m.mode(), SimMode::Off);
            assert_eq!(m.watchdog_ms(), 0);
        });
    }
    assert!(matches!(d.write(&cmd), Err(DriverError::WrongPhase { .. })));
    // The order on the wire: stop, brake, off, watchdog off.
    let cmds: Vec<Command> = bus
        .sent_frames()
        .iter()
        .filter(|(_, f)| f.id() == 0x141)
        .filter_map(|(_, f)| match decode(f).ok()? {
            Message::Request { request, .. } => Some(request.command()),
            _ => None,
        })
        .collect();
    let tail = &cmds[cmds.len() - 4..];
    assert_eq!(
        tail,
        [
            Command::Stop,
            Command::BrakeLock,
            Command::Shutdown,
            Command::CommWatchdog
        ]
    );
}

#[test]
fn a_loop_faster_than_the_bus_is_throttled_not_faulted() {
    // 1 kHz with 5 motors reading 0x92 every cycle needs ~2.6 ms of bus per cycle: the driver
    // keeps at most max_in_flight cycles per motor on the bus and skips the rest.
    let (bus, mut d) = active(LARGE);
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Base,
            Setpoint::Velocity {
                velocity_rad_s: 0.3,
            },
        )],
    );
    for _ in 0..2000 {
        d.write(&cmd).unwrap();
        bus.advance(Duration::from_millis(1));
        d.read().unwrap();
    }
    let s = d.state().stats;
    assert!(s.skipped > 0, "{s:?}");
    let cycles_served = s.replies as f64 / 10.5;
    assert!(cycles_served > 600.0, "{s:?}: the bus is kept busy");
    let q = drive(&d, DriveKind::Base);
    assert!((q - 0.6).abs() < 0.05, "{q}");
}

#[test]
fn broadcast_requests_are_answered_by_each_motor() {
    let (bus, _d) = setup(LARGE);
    let mut t = bus.transport();
    use pbt_plugin_myactuator_can::transport::Transport;
    t.send(&Request::ReadStatus1.encode(pbt_myactuator_protocol::Address::Broadcast))
        .unwrap();
    let mut ids = Vec::new();
    while let Some(f) = t.recv_timeout(Duration::from_millis(5)).unwrap() {
        if f.id() >= 0x241 {
            ids.push(f.id());
        }
    }
    assert_eq!(ids, [0x241, 0x242, 0x243, 0x244, 0x245]);
}

#[test]
fn interface_sim_runs_in_real_time() {
    let c = cfg(MEDIUM);
    let t = open_transport(&c).unwrap();
    let mut d = ModuleDriver::configure(c, t).unwrap();
    d.activate().unwrap();
    let cmd = ModuleCommand::joints(
        d.config(),
        &[(
            DriveKind::Base,
            Setpoint::Position {
                position_rad: 0.05,
                max_velocity_rad_s: 1.0,
                max_torque_nm: 0.0,
            },
        )],
    );
    for _ in 0..40 {
        d.cycle(&cmd).unwrap();
    }
    assert!(d.state().drives[0].position_rad > 0.0);
    d.deactivate(true).unwrap();
}

/// The conformance suite's loop: read/write as fast as the CPU goes, in real time, on a busy
/// machine. Regression: a thread preempted between draining the replies and judging deadlines
/// (or oversleeping in a lifecycle step) saw replies that had arrived as missing.
#[test]
fn a_real_time_loop_on_a_busy_machine_has_no_false_timeouts() {
    let c = cfg(LARGE);
    for round in 0..5 {
        let bus = sim_bus_for(&c, SimClock::real_time());
        let mut d = ModuleDriver::configure(c.clone(), bus.transport())
            .unwrap_or_else(|e| panic!("round {round}: {e}"));
        d.activate().unwrap();
        let mut cmd = ModuleCommand::keep(&c);
        for (m, s) in cmd.motors.iter_mut().zip(&d.state().motors) {
            *m = Setpoint::Position {
                position_rad: s.position_rad,
                max_velocity_rad_s: 0.0,
                max_torque_nm: 0.0,
            };
        }
        for k in 0..2000 {
            if let Err(e) = d.read() {
                panic!("round {round}, cycle {k}: {e}");
            }
            d.write(&cmd).unwrap();
        }
        d.deactivate(true)
            .unwrap_or_else(|e| panic!("round {round}: {e}"));
    }
}

#[test]
fn interface_can_fails_clearly_on_this_machine() {
    let c = cfg(&LARGE.replace("interface = \"sim\"", "interface = \"pbtnocan0\""));
    let Err(e) = open_transport(&c) else {
        panic!("an interface named pbtnocan0 should not exist")
    };
    let e = e.to_string();
    assert!(e.contains("cannot open CAN interface \"pbtnocan0\""), "{e}");
}
