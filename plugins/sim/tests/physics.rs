//! The simulated module's behaviour, on the plain Rust type (rlib).

use pbt_plugin_sdk::{
    clutch, clutch_request, motor_mode, Commands, Config, CycleTime, Driver, Feedback,
    ModuleDescription,
};
use pbt_plugin_sim::SimDriver;

fn sim(own: &str, theta0: f64) -> SimDriver {
    let mut d = ModuleDescription::example_large();
    d.theta0 = theta0;
    let text = format!("{own}\n{}", d.to_config_text());
    SimDriver::configure(&Config::parse(&text).unwrap()).unwrap()
}

fn t(k: u64) -> CycleTime {
    CycleTime {
        now_ns: k * 1_000_000,
        period_ns: 1_000_000,
        cycle: k,
    }
}

/// Position commands: base φ, linear motors at r_lin θ/2, bending motors at `bend`.
fn position(phi: f64, theta: f64, bend: f64, clutch: u32) -> Commands {
    let mut c = Commands {
        n_motors: 5,
        clutch,
        ..Commands::default()
    };
    let alpha = [phi, 1.5 * theta, 1.5 * theta, bend, bend];
    for (m, a) in c.motors.iter_mut().zip(alpha) {
        m.mode = motor_mode::POSITION;
        m.position_rad = a;
    }
    c
}

fn run(s: &mut SimDriver, c: &Commands, from: u64, n: u64, fb: &mut Feedback) {
    for k in from..from + n {
        s.read(&t(k), fb).unwrap();
        s.write(&t(k), c).unwrap();
    }
}

#[test]
fn position_control_reaches_the_setpoint_against_gravity() {
    let mut s = sim("", 1.0);
    let mut fb = Feedback::default();
    run(&mut s, &position(0.3, 0.5, 0.0, 0), 0, 3000, &mut fb);
    assert!((s.phi() - 0.3).abs() < 1e-3, "φ = {}", s.phi());
    // The load pulls the scissor: a small steady error of the PD loop is expected.
    assert!((s.theta() - 0.5).abs() < 0.01, "θ = {}", s.theta());
    assert_eq!(fb.clutch & 0xFF, clutch::RELEASED);
    assert_ne!(
        fb.clutch & clutch::SENSED,
        0,
        "the simulated clutch is what a sensor sees"
    );
    assert!((fb.motors[1].position_rad - fb.motors[2].position_rad).abs() < 1e-9);
    assert!(
        fb.motors[1].current_a.abs() > 0.0,
        "holding against gravity takes current"
    );
}

#[test]
fn same_seed_same_run() {
    let noisy = "seed = 42\n[noise]\nposition_rad = 1e-4\nvelocity_rad_s = 1e-3\ncurrent_a = 0.01";
    let go = |own: &str| {
        let mut s = sim(own, 1.0);
        let mut fb = Feedback::default();
        let mut trace = Vec::new();
        for k in 0..500 {
            s.read(&t(k), &mut fb).unwrap();
            trace.push(fb.motors[1].position_rad.to_bits());
            s.write(&t(k), &position(0.1 * k as f64 / 500.0, 0.6, 0.0, 0))
                .unwrap();
        }
        trace
    };
    assert_eq!(go(noisy), go(noisy));
    assert_ne!(go(noisy), go(&noisy.replace("42", "43")));
}

#[test]
fn clutch_engages_only_at_zero_and_then_bends() {
    let mut s = sim("", 0.4);
    let mut fb = Feedback::default();
    // Away from θ = 0 the clutch refuses.
    run(
        &mut s,
        &position(0.0, 0.4, 0.0, clutch_request::ENGAGE),
        0,
        10,
        &mut fb,
    );
    assert_eq!(fb.clutch & 0xFF, clutch::RELEASED);
    assert!(
        fb.fault_text().contains("cannot engage"),
        "{}",
        fb.fault_text()
    );
    // Stretch fully, then engage.
    run(&mut s, &position(0.0, 0.0, 0.0, 0), 10, 2000, &mut fb);
    assert!(s.theta().abs() < 0.02, "θ = {}", s.theta());
    run(
        &mut s,
        &position(0.0, 0.0, 0.0, clutch_request::ENGAGE),
        2010,
        1,
        &mut fb,
    );
    run(&mut s, &position(0.0, 0.0, 0.0, 0), 2011, 10, &mut fb);
    assert_eq!(fb.clutch & 0xFF, clutch::MOVING);
    run(&mut s, &position(0.0, 0.0, 0.0, 0), 2021, 100, &mut fb);
    assert_eq!(fb.clutch & 0xFF, clutch::ENGAGED);
    // Bend to −0.5 rad: bending motors at r_rev θ, linear motors hold 0.
    run(&mut s, &position(0.0, 0.0, -1.0, 0), 2121, 3000, &mut fb);
    assert!((s.theta() + 0.5).abs() < 0.01, "θ = {}", s.theta());
    // Release away from zero is refused.
    run(
        &mut s,
        &position(0.0, 0.0, -1.0, clutch_request::RELEASE),
        5121,
        5,
        &mut fb,
    );
    assert_eq!(fb.clutch & 0xFF, clutch::ENGAGED);
    assert!(fb.fault_text().contains("cannot release"));
}

#[test]
fn unpowered_scissor_folds_under_its_load() {
    let mut s = sim("", 1.0);
    let mut fb = Feedback::default();
    let off = Commands {
        n_motors: 5,
        ..Commands::default()
    };
    run(&mut s, &off, 0, 500, &mut fb);
    assert!(s.theta() > 1.05, "θ = {}", s.theta());
}
