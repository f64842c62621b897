//! The driver's servo layer on simulated servos behind a real pseudo-terminal: every byte goes
//! through the kernel's tty layer and the `serialport` code that drives a real adapter.

mod common;

use std::time::{Duration, Instant};

use pbt_dynamixel_protocol::control_table::model;
use pbt_dynamixel_protocol::sim::{SimBus, SimServo};
use pbt_dynamixel_protocol::Id;
use pbt_plugin_dynamixel::config::DriverConfig;
use pbt_plugin_dynamixel::line::{Line, SimLine};
use pbt_plugin_dynamixel::servos::{exchange_time_s, Goal, ServoError, Servos, RAD_PER_COUNT};
use pbt_plugin_sdk::Config;

fn config(own: &str) -> DriverConfig {
    let c = Config::parse(&common::config_text(own)).unwrap();
    DriverConfig::parse(&c).unwrap_or_else(|e| panic!("{}", e.message))
}

/// Three XM430-W350 with IDs 1–3 at 2048 counts, set up at `baud_value` (6: 4 Mbps) with a
/// Return Delay Time of `delay` (2 µs units).
fn bus(baud_value: u8, delay: u8) -> SimBus {
    let mut b = SimBus::new();
    for id in 1..=3 {
        let mut s = SimServo::new(model::XM430_W350, Id::new(id).unwrap(), 2048).unwrap();
        s.preset(8, &[baud_value]);
        s.preset(9, &[delay]);
        b.add(s);
    }
    b
}

fn servos(own: &str, bus: SimBus) -> Result<Servos, ServoError> {
    let cfg = config(own);
    let line = Line::Sim(Box::new(SimLine::new(bus, cfg.baud).unwrap()));
    Servos::configure(cfg, line)
}

const FAST: &str = "port = \"sim\"\nbaud = 4000000\n";

/// Runs cycles (1 ms of servo motion each) until `done` or 3 s; the last poll's outcome.
fn run(
    s: &mut Servos,
    goals: &[Goal],
    mut done: impl FnMut(&Servos) -> bool,
) -> Result<(), ServoError> {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        s.start_cycle(goals)?;
        std::thread::sleep(Duration::from_millis(1));
        if let Some(b) = s.line().sim() {
            b.advance(1e-3);
        }
        if s.poll()? && done(s) {
            return Ok(());
        }
    }
    panic!("not done within 3 s: {:?}", s.state());
}

#[test]
fn the_bus_time_is_the_bytes_counted_by_hand() {
    // SYNC_WRITE of 8 bytes to 3 servos: 10 + 4 + 3·9 = 41 bytes; SYNC_READ of 3: 10 + 4 + 3 =
    // 17; three answers of 21 bytes: 3 · 32 = 96. 154 bytes of 10 bits.
    let t = exchange_time_s(3, 57_600, 0.0);
    assert!((t - 154.0 * 10.0 / 57_600.0).abs() < 1e-12, "{t}");
    assert!((exchange_time_s(3, 4_000_000, 0.0) - 154e-5 / 4.0).abs() < 1e-12);
    // The factory setup (57 600 baud, 500 µs return delay) cannot carry a 1 kHz cycle.
    let e = servos("port = \"sim\"\n", bus(1, 250))
        .unwrap_err()
        .to_string();
    let want = (154.0 * 10.0 / 57_600.0 + 3.0 * 500e-6) * 1e6;
    assert!(
        e.contains(&format!("takes {want:.0} µs on the bus at 57600 baud"))
            && e.contains("longer than the host's 1000 µs cycle"),
        "{e}"
    );
}

#[test]
fn servos_reach_their_goals_through_the_pty() {
    let mut s = servos(FAST, bus(6, 0)).unwrap();
    assert_eq!(s.limits()[0].max_position, 4095);
    assert_eq!(s.limits()[0].firmware, 46);
    s.activate().unwrap();
    assert!(s.state().iter().all(|x| x.torque_on && x.position == 2048));
    let goals = [
        Goal::Position {
            angle_rad: -0.25,
            max_velocity_rad_s: 0.0,
        },
        Goal::Position {
            angle_rad: 0.0,
            max_velocity_rad_s: 0.0,
        },
        Goal::Position {
            angle_rad: 0.5,
            max_velocity_rad_s: 0.0,
        },
    ];
    let want = [
        2048 - (0.25 / RAD_PER_COUNT).round() as i64,
        2048,
        2048 + (0.5 / RAD_PER_COUNT).round() as i64,
    ];
    run(&mut s, &goals, |s| {
        s.state().iter().zip(&want).all(|(x, w)| x.position == *w)
    })
    .unwrap();
    assert!((s.angle_of(2, s.state()[2].position) - 0.5).abs() < RAD_PER_COUNT);
    // The servos hold what the driver wrote: their goal registers say so.
    let b = s.line().sim().unwrap();
    assert_eq!(b.servo(3).unwrap().value(116), Some(want[2]));
    assert_eq!(b.servo(3).unwrap().value(64), Some(1));
    // Deactivate's SYNC_WRITE has no answer: the servos' registers show it once it crossed
    // the pty (the line is pumped on each receive).
    s.deactivate(true).unwrap();
    let start = Instant::now();
    while s.line().sim().unwrap().servo(1).unwrap().value(64) != Some(0) {
        assert!(
            start.elapsed() < Duration::from_secs(2),
            "torque still on after deactivate"
        );
        let _ = s.line().receive(&mut Vec::new());
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_servo_of_another_model_is_refused() {
    let mut b = SimBus::new();
    for id in 1..=3 {
        let m = if id == 2 {
            model::XL430_W250
        } else {
            model::XM430_W350
        };
        let mut s = SimServo::new(m, Id::new(id).unwrap(), 2048).unwrap();
        s.preset(8, &[6]);
        s.preset(9, &[0]);
        b.add(s);
    }
    let e = servos(FAST, b).unwrap_err().to_string();
    assert!(
        e.contains(
            "servo 1 (ID 2) is an XL430-W250 (model 1060), the config says XM430-W350 (model 1020)"
        ),
        "{e}"
    );
}

#[test]
fn a_missing_servo_is_named_at_configure() {
    let mut b = bus(6, 0);
    b.remove(3);
    let e = servos(FAST, b).unwrap_err().to_string();
    assert!(e.contains("servo 2 (ID 3) did not answer PING"), "{e}");
}

#[test]
fn a_servo_that_falls_silent_is_a_timeout_naming_it() {
    let mut s = servos(FAST, bus(6, 0)).unwrap();
    s.activate().unwrap();
    let hold = [Goal::Position {
        angle_rad: 0.0,
        max_velocity_rad_s: 0.0,
    }; 3];
    run(&mut s, &hold, |_| true).unwrap();
    s.line().sim().unwrap().remove(2);
    let e = run(&mut s, &hold, |_| false).unwrap_err();
    assert!(matches!(e, ServoError::NoReply(_)), "{e}");
    assert!(
        e.to_string()
            .contains("servo 1 (ID 2) did not answer the SYNC_READ within 50 ms"),
        "{e}"
    );
}

#[test]
fn a_hardware_error_is_a_fault_with_its_cause() {
    let mut s = servos(FAST, bus(6, 0)).unwrap();
    s.activate().unwrap();
    let hold = [Goal::Position {
        angle_rad: 0.0,
        max_velocity_rad_s: 0.0,
    }; 3];
    run(&mut s, &hold, |_| true).unwrap();
    // Overheating: the servo turns its torque off and sets the alert bit of every answer.
    s.line()
        .sim()
        .unwrap()
        .servo(3)
        .unwrap()
        .raise_hardware_error(0x04);
    let e = run(&mut s, &hold, |_| false).unwrap_err().to_string();
    assert!(
        e.contains("servo 2 (ID 3): hardware error 0x04 (overheating)"),
        "{e}"
    );
    assert_eq!(s.state()[2].hardware_error, 0x04);
}

#[test]
fn a_goal_beyond_the_position_limits_is_refused_before_it_is_sent() {
    let mut s = servos(FAST, bus(6, 0)).unwrap();
    s.activate().unwrap();
    // 2048 + 2.0 rad / (2π/4096) = 3352 counts is fine; 3.5 rad = 4330 is past 4095.
    let mut goals = [Goal::Position {
        angle_rad: 0.0,
        max_velocity_rad_s: 0.0,
    }; 3];
    goals[1] = Goal::Position {
        angle_rad: 3.5,
        max_velocity_rad_s: 0.0,
    };
    let e = s.start_cycle(&goals).unwrap_err().to_string();
    assert!(
        e.contains(
            "servo 1 (ID 2): goal 3.5000 rad = 4330 counts is outside its position limits 0–4095"
        ),
        "{e}"
    );
}

#[test]
fn a_bad_config_names_the_field() {
    let text =
        common::config_text("port = \"sim\"\nservos = [{ id = 1 }, { id = 2, direction = 2 }]\n");
    let e = DriverConfig::parse(&Config::parse(&text).unwrap()).unwrap_err();
    assert_eq!(
        e.message,
        "dynamixel config: field `servos[1].direction`: must be 1 or -1, got 2"
    );
    let text = common::config_text("port = \"sim\"\nbaud = 100000\n");
    let e = DriverConfig::parse(&Config::parse(&text).unwrap()).unwrap_err();
    assert!(
        e.message
            .contains("field `baud`: 100000 is not an X-series baud rate"),
        "{}",
        e.message
    );
    let text = common::config_text("port = \"sim\"\nservos = [{ id = 1 }, { id = 1 }]\n");
    let e = DriverConfig::parse(&Config::parse(&text).unwrap()).unwrap_err();
    assert!(
        e.message
            .contains("field `servos[1].id`: ID 1 is servos[0]'s too"),
        "{}",
        e.message
    );
}
