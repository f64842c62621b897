//! The world against the rigid-body model it is built on, and its own rules: a static hold
//! carries exactly g(q), modules are coupled, the clutch locks θ while it switches, contacts
//! stop the arm.

use pbt_dynamics::Dynamics;
use pbt_model::{ArmSpec, Mode};
use pbt_world::{
    ClutchRequest, ClutchState, MotorMode, Setpoint, Settings, Touched, World, WorldOptions,
};

fn two_units(modes: &str, q0: [f64; 4]) -> ArmSpec {
    let mut spec = ArmSpec::demo_two_units();
    spec.modes = modes.parse().unwrap();
    spec.q0 = q0.to_vec();
    spec
}

fn world(spec: &ArmSpec) -> World {
    World::new(spec, &[Settings::default()], WorldOptions::default()).unwrap()
}

/// Module k's motors' setpoints now (what they hold).
fn setpoints_of(w: &World, k: usize) -> Vec<Setpoint> {
    w.module(k)
        .unwrap()
        .motors
        .iter()
        .map(|m| m.command)
        .collect()
}

/// Joint torques (φ, θ) module k's motors apply, from their readings: the base motor, and the
/// drive the clutch couples through its ratio (`k α/θ` each).
fn joint_torques(w: &mut World, k: usize) -> [f64; 2] {
    let mut r = pbt_world::ModuleReading::default();
    w.read_module(k, &mut r).unwrap();
    let unit = &w.spec().units[k - 1];
    let m = w.module(k).unwrap();
    let mode = m.mode();
    let ratio = unit.transmission().theta_ratio(mode);
    let drive = if mode == Mode::Bending {
        &m.bending
    } else {
        &m.linear
    };
    let theta: f64 = drive.iter().map(|&i| ratio * r.motors[i].torque_nm).sum();
    [r.motors[m.base].torque_nm, theta]
}

#[test]
fn a_static_hold_carries_exactly_the_gravity_torques() {
    for (modes, q0) in [
        ("PB", [0.3, 1.0, -0.4, 0.6]),
        ("BP", [0.0, 0.5, 1.0, 2.0]),
        ("BB", [0.2, -0.7, 0.5, 1.1]),
    ] {
        let spec = two_units(modes, q0);
        let mut w = world(&spec);
        for _ in 0..8000 {
            w.step(1e-3).unwrap();
        }
        assert!(
            w.qd().iter().all(|v| v.abs() < 1e-7),
            "{modes}: at rest, q̇ = {:?}",
            w.qd()
        );
        let g = Dynamics::new(&spec, &spec.modes)
            .unwrap()
            .gravity_torques(w.q())
            .unwrap();
        let q = w.q().to_vec();
        for k in 1..=2 {
            let tau = joint_torques(&mut w, k);
            for (j, t) in tau.iter().enumerate() {
                let want = g[2 * (k - 1) + j];
                assert!(
                    (t - want).abs() < 1e-6,
                    "{modes} module {k} joint {j}: motors {t} N·m, g(q) {want} N·m at q = {q:?}"
                );
            }
        }
        // The motors sag by τ/kp from where they were told to hold, no more.
        let kp = w.module(1).unwrap().motors[0].kp;
        for (a, b) in q.iter().zip(q0) {
            assert!(
                (a - b).abs() < 40.0 / kp * 3.0,
                "{modes}: {q:?} far from {q0:?}"
            );
        }
    }
}

#[test]
fn turning_the_upper_module_pushes_back_on_the_lower_one() {
    // Unit 1 straight (P at full stretch): both base axes vertical, so φ₂'s acceleration reacts
    // on φ₁ through M[φ₁, φ₂] = the upper unit's inertia about the common axis.
    let spec = two_units("PP", [0.0, 0.0, 0.0, 1.0]);
    let mut w = world(&spec);
    for _ in 0..200 {
        w.step(1e-3).unwrap();
    }
    let standing = joint_torques(&mut w, 1)[0].abs();
    let m2 = w.module(2).unwrap().motors.len();
    let mut set = setpoints_of(&w, 2);
    set[0].position_rad = 1.0;
    w.command_module(2, &set[..m2], ClutchRequest::Keep)
        .unwrap();
    let (mut peak, mut sway): (f64, f64) = (0.0, 0.0);
    for _ in 0..300 {
        w.step(1e-3).unwrap();
        peak = peak.max(joint_torques(&mut w, 1)[0].abs());
        sway = sway.max(w.q()[0].abs());
    }
    assert!(standing < 1e-6, "φ₁ carries nothing at rest: {standing}");
    assert!(peak > 0.1, "φ₂'s turn reached φ₁: peak {peak} N·m");
    assert!(sway > 1e-5, "φ₁ gave way a little: {sway}");
    assert!((w.q()[2] - 1.0).abs() < 0.02, "φ₂ got there: {}", w.q()[2]);
}

#[test]
fn the_clutch_locks_theta_while_it_switches_then_the_unit_bends() {
    let spec = two_units("PP", [0.0, 0.3, 0.0, 1.0]);
    let mut w = world(&spec);
    let hold = setpoints_of(&w, 1);
    // Engaging away from θ = 0 is refused with the reason.
    w.command_module(1, &hold, ClutchRequest::Engage).unwrap();
    let m = w.module(1).unwrap();
    assert_eq!(m.clutch, ClutchState::Released);
    assert!(m.fault_text.contains("cannot engage"), "{}", m.fault_text);
    // Stretch to θ = 0 (linear drive: α = r_lin θ/2), wait to rest, engage.
    let mut stretch = hold.clone();
    for &i in &w.module(1).unwrap().linear.clone() {
        stretch[i].position_rad = 0.0;
    }
    w.command_module(1, &stretch, ClutchRequest::Keep).unwrap();
    for _ in 0..1500 {
        w.step(1e-3).unwrap();
    }
    assert!(w.q()[1].abs() < 1e-3, "stretched: θ = {}", w.q()[1]);
    w.command_module(1, &stretch, ClutchRequest::Engage)
        .unwrap();
    assert!(matches!(
        w.module(1).unwrap().clutch,
        ClutchState::Moving { engage: true, .. }
    ));
    assert_eq!(
        w.modes().to_string(),
        "PP",
        "still prismatic while switching"
    );
    // Ask θ to bend while switching: it stays locked at 0.
    let mut bend = stretch.clone();
    let r_rev = spec.units[0].r_rev;
    for &i in &w.module(1).unwrap().bending.clone() {
        bend[i].position_rad = r_rev * 0.5;
    }
    w.command_module(1, &bend, ClutchRequest::Keep).unwrap();
    for _ in 0..40 {
        w.step(1e-3).unwrap();
        assert_eq!(w.q()[1], 0.0, "θ locked while the clutch moves");
    }
    for _ in 0..2000 {
        w.step(1e-3).unwrap();
    }
    assert_eq!(w.module(1).unwrap().clutch, ClutchState::Engaged);
    assert_eq!(w.modes().to_string(), "BP");
    assert!(
        (w.q()[1] - 0.5).abs() < 0.02,
        "bent to 0.5 rad: θ = {}",
        w.q()[1]
    );
}

#[test]
fn unpowered_the_passive_arm_keeps_its_energy_when_nothing_dissipates() {
    // No friction, motors off: rotor inertias are kinetic energy the rigid-body model does not
    // count, so zero them too; what is left is the coupled rigid-body system.
    let spec = two_units("BB", [0.0, 0.05, 0.0, 0.05]);
    let mut s = Settings::default();
    s.motor.friction_nm_s_per_rad = 0.0;
    s.motor.rotor_inertia_kgm2 = 0.0;
    s.joint_friction_nm_s_per_rad = 0.0;
    let mut w = World::new(
        &spec,
        &[s],
        WorldOptions {
            substeps_per_ms: 20,
            ..WorldOptions::default()
        },
    )
    .unwrap();
    let off = [Setpoint {
        mode: MotorMode::Off,
        ..Setpoint::default()
    }; 5];
    w.command_module(1, &off, ClutchRequest::Keep).unwrap();
    w.command_module(2, &off[..3], ClutchRequest::Keep).unwrap();
    w.set_module_state(1, [0.0, 0.05], [3.0, 0.0]).unwrap();
    let d = Dynamics::new(&spec, &spec.modes).unwrap();
    let e0 = d.energy(w.q(), w.qd()).unwrap().total();
    // Falling over from near upright while turning, within the joint limits.
    for _ in 0..300 {
        w.step(1e-3).unwrap();
    }
    assert!(
        w.q()[1].abs() < 1.9 && w.q()[3].abs() < 1.9,
        "within limits: {:?}",
        w.q()
    );
    let e1 = d.energy(w.q(), w.qd()).unwrap().total();
    assert!(
        w.qd().iter().any(|v| v.abs() > 0.5),
        "it swings: {:?}",
        w.qd()
    );
    // Semi-implicit Euler at 20 kHz: bounded, first-order error.
    assert!(((e1 - e0) / e0).abs() < 5e-3, "energy {e0} → {e1}");
}

/// The table scene without its shelf (which the upright arm touches), and the front wall's
/// index among its objects.
fn table_without_shelf() -> (pbt_scene::Scene, usize) {
    let mut scene = pbt_scene::reference("table").unwrap();
    scene.objects.retain(|o| o.name != "shelf");
    let wall = scene
        .objects
        .iter()
        .position(|o| o.name == "front wall")
        .unwrap();
    (scene, wall)
}

#[test]
fn bending_into_the_wall_is_a_contact_and_stops_the_arm() {
    let (scene, wall) = table_without_shelf();
    for (phi, hits) in [(0.0, true), (std::f64::consts::PI, false)] {
        let spec = two_units("BB", [phi, 0.0, 0.0, 0.0]);
        let mut w = world(&spec).with_scene(&scene).unwrap();
        let mut set = setpoints_of(&w, 1);
        let r_rev = spec.units[0].r_rev;
        for &i in &w.module(1).unwrap().bending.clone() {
            set[i].position_rad = r_rev * 1.5;
            set[i].max_velocity_rad_s = r_rev * 1.0;
        }
        w.command_module(1, &set, ClutchRequest::Keep).unwrap();
        w.step(1e-3).unwrap();
        assert!(
            w.contacts().is_empty(),
            "upright, the arm is clear: {:?}",
            w.contacts()
        );
        let mut first = None;
        for _ in 0..3000 {
            w.step(1e-3).unwrap();
            if first.is_none() && !w.contacts().is_empty() {
                first = Some((w.contacts()[0], w.q().to_vec()));
            }
        }
        match (hits, first) {
            (true, Some((c, q_hit))) => {
                assert_eq!(c.other, Touched::Object(wall), "{c:?}");
                assert!(c.depth >= 0.0 && c.depth < 0.01, "caught early: {c:?}");
                assert!(w.stopped());
                assert!(
                    q_hit[1] > 0.5 && q_hit[1] < 1.5,
                    "stopped on the way: θ₁ = {}",
                    q_hit[1]
                );
                assert!(
                    (w.q()[1] - q_hit[1]).abs() < 0.02,
                    "held there: {} vs {}",
                    w.q()[1],
                    q_hit[1]
                );
            }
            (false, None) => assert!((w.q()[1] - 1.5).abs() < 0.02, "bent freely: {}", w.q()[1]),
            (hits, first) => panic!("φ₁ = {phi}: expected contact {hits}, got {first:?}"),
        }
    }
}

#[test]
fn with_a_penalty_response_the_wall_pushes_back_and_the_arm_rests_against_it() {
    let (scene, wall) = table_without_shelf();
    let spec = two_units("BB", [0.0, 0.0, 0.0, 0.0]);
    let (k, c) = (50_000.0, 500.0);
    let options = WorldOptions {
        contact: pbt_world::ContactResponse::Penalty {
            stiffness_n_per_m: k,
            damping_n_s_per_m: c,
        },
        ..WorldOptions::default()
    };
    let mut w = World::new(&spec, &[Settings::default()], options)
        .unwrap()
        .with_scene(&scene)
        .unwrap();
    let hold = setpoints_of(&w, 1);
    let mut set = hold.clone();
    let r_rev = spec.units[0].r_rev;
    for &i in &w.module(1).unwrap().bending.clone() {
        set[i].position_rad = r_rev * 1.5;
        set[i].max_velocity_rad_s = r_rev * 1.0;
    }
    w.command_module(1, &set, ClutchRequest::Keep).unwrap();
    for _ in 0..4000 {
        w.step(1e-3).unwrap();
    }
    assert!(!w.stopped(), "a penalty contact does not stop the arm");
    let touch = *w
        .contacts()
        .iter()
        .filter(|c| c.other == Touched::Object(wall))
        .max_by(|a, b| a.depth.total_cmp(&b.depth))
        .expect("resting against the wall");
    assert!(
        touch.depth > 0.0 && touch.depth < 0.01,
        "a few mm in: {touch:?}"
    );
    assert!(w.q()[1] < 1.45, "held back by the wall: θ₁ = {}", w.q()[1]);
    assert!(
        w.qd().iter().all(|v| v.abs() < 1e-3),
        "at rest: {:?}",
        w.qd()
    );
    // At rest the push is the spring's alone, along the wall's normal.
    let f = touch.force;
    assert!(f.norm() > 1.0, "{touch:?}");
    let n = f.normalize();
    assert!(
        (f.norm() - k * touch.depth).abs() < 0.02 * f.norm() + c * 1e-3,
        "|F| = {} vs k·depth = {}",
        f.norm(),
        k * touch.depth
    );
    assert!(
        n.x < -0.5 && n.y.abs() < 1e-6,
        "the front wall pushes back towards the base: {n:?}"
    );
    // Statics with the Jacobian column of the bending joint from the kinematics (y_mid ×
    // (p − o_mid)): motor torque + contact torque = g(q) on θ₁, summed over every touch.
    let frames = pbt_kinematics::Arm::new(&spec)
        .frames(w.q(), &spec.modes)
        .unwrap();
    let mid = frames
        .iter()
        .find(|f| f.unit == 1 && f.name == pbt_kinematics::FrameName::Mid)
        .unwrap()
        .pose;
    let axis = mid.r.column(1).into_owned();
    let contact_theta1: f64 = w
        .contacts()
        .iter()
        .filter(|c| matches!(c.other, Touched::Object(_)))
        .map(|c| axis.cross(&(c.point - mid.p)).dot(&c.force))
        .sum();
    let g = Dynamics::new(&spec, &spec.modes)
        .unwrap()
        .gravity_torques(w.q())
        .unwrap();
    let motor = joint_torques(&mut w, 1)[1];
    assert!(
        (motor + contact_theta1 - g[1]).abs() < 0.02 * g[1].abs().max(1.0),
        "θ₁: motor {motor} + contact {contact_theta1} vs g {}",
        g[1]
    );
    // Taken back, the arm leaves the wall.
    w.command_module(1, &hold, ClutchRequest::Keep).unwrap();
    for _ in 0..3000 {
        w.step(1e-3).unwrap();
    }
    assert!(w.contacts().is_empty(), "{:?}", w.contacts());
    assert!(w.q()[1].abs() < 0.02, "back upright: {}", w.q()[1]);
}

/// The feed-forward a controller computes with `pbt-dynamics` (τ = ID(q, q̇, q̈) plus the
/// rotors' k²J q̈), sent as motor torques through the drives, makes the world accelerate by
/// exactly that q̈: the world's physics and the dynamics process's model agree.
#[test]
fn the_world_accelerates_exactly_as_the_feed_forward_asks() {
    let mut rng = pbt_world::SplitMix64::new(20240607);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
    let mut s = Settings::default();
    s.motor.friction_nm_s_per_rad = 0.0;
    s.joint_friction_nm_s_per_rad = 0.0;
    let rotor = s.motor.rotor_inertia_kgm2;
    let mut worst: f64 = 0.0;
    for modes in ["PP", "PB", "BP", "BB"] {
        for _ in 0..10 {
            let mut spec = ArmSpec::demo_two_units();
            spec.modes = modes.parse().unwrap();
            let theta = |m: char, u: &mut dyn FnMut(f64, f64) -> f64| {
                if m == 'P' {
                    u(0.3, 2.5)
                } else {
                    u(-1.5, 1.5)
                }
            };
            let m: Vec<char> = modes.chars().collect();
            spec.q0 = vec![
                uniform(-1.0, 1.0),
                theta(m[0], &mut uniform),
                uniform(-1.0, 1.0),
                theta(m[1], &mut uniform),
            ];
            let qd: Vec<f64> = (0..4).map(|_| uniform(-0.5, 0.5)).collect();
            let qdd: Vec<f64> = (0..4).map(|_| uniform(-1.0, 1.0)).collect();
            let h = 2.5e-4;
            let mut w = World::new(&spec, &[s.clone()], WorldOptions::default()).unwrap();
            w.set_module_state(1, [spec.q0[0], spec.q0[1]], [qd[0], qd[1]])
                .unwrap();
            w.set_module_state(2, [spec.q0[2], spec.q0[3]], [qd[2], qd[3]])
                .unwrap();
            let d = Dynamics::new(&spec, &spec.modes).unwrap();
            let tau = d.inverse_dynamics(&spec.q0, &qd, &qdd).unwrap();
            for k in 1..=2 {
                let unit = &spec.units[k - 1];
                let module = w.module(k).unwrap();
                let mode = module.mode();
                let ratio = unit.transmission().theta_ratio(mode);
                let drive = if mode == Mode::Bending {
                    module.bending.clone()
                } else {
                    module.linear.clone()
                };
                let n_drive = drive.len() as f64;
                let (p, t) = (2 * (k - 1), 2 * (k - 1) + 1);
                let mut set = vec![
                    Setpoint {
                        mode: MotorMode::Torque,
                        ..Setpoint::default()
                    };
                    module.motors.len()
                ];
                set[module.base].torque_nm = tau[p] + rotor * qdd[p];
                // τ_θ = k Σ τ_motor, and each rotor adds k² J to θ's inertia.
                let per_motor =
                    (tau[t] + n_drive * ratio * ratio * rotor * qdd[t]) / (ratio * n_drive);
                for &i in &drive {
                    set[i].torque_nm = per_motor;
                }
                w.command_module(k, &set, ClutchRequest::Keep).unwrap();
            }
            w.step(h).unwrap();
            for j in 0..4 {
                let got = (w.qd()[j] - qd[j]) / h;
                worst = worst.max((got - qdd[j]).abs());
                assert!(
                    (got - qdd[j]).abs() < 1e-9,
                    "{modes} joint {j}: q̈ {got} vs {} at q = {:?}",
                    qdd[j],
                    spec.q0
                );
            }
        }
    }
    eprintln!("largest q̈ difference {worst:e} rad/s²");
}

fn grasp_scene(bottle_at: &nalgebra::Vector3<f64>) -> pbt_scene::Scene {
    let (x, y, z) = (bottle_at.x, bottle_at.y, bottle_at.z);
    let text = format!(
        "name = \"grasp\"\n\
         [[object]]\nname = \"table\"\nbox = {{ lo = [0.2, -0.2, -0.1], hi = [0.7, 0.2, 0.15] }}\n\
         [[object]]\nname = \"bottle\"\nmass = 0.5\n\
         cylinder = {{ a = [{x}, {y}, {}], b = [{x}, {y}, {}], radius = 0.03 }}\n",
        z - 0.06,
        z + 0.06
    );
    pbt_scene::parse(&text, "grasp.toml").unwrap()
}

#[test]
fn a_grasp_loads_the_arm_carries_the_bottle_and_a_release_sets_it_on_the_table() {
    let spec = two_units("BB", [0.0, 1.2, 0.0, 0.0]);
    let arm = pbt_kinematics::Arm::new(&spec);
    let ee = arm.ee(&spec.q0, &spec.modes).unwrap();
    let mut w = world(&spec).with_scene(&grasp_scene(&ee)).unwrap();
    assert_eq!(w.movables().len(), 1);
    assert!((w.movables()[0].center() - ee).norm() < 1e-12);
    w.command_gripper(0.0).unwrap();
    for _ in 0..3000 {
        w.step(1e-3).unwrap();
    }
    let g = *w.gripper().unwrap();
    assert_eq!(g.held, Some(0), "{g:?}");
    assert!(
        (g.width_m - 0.06).abs() < 1e-12,
        "the fingers stop on the bottle: {g:?}"
    );
    assert!(
        w.contacts().is_empty(),
        "the bottle is no obstacle: {:?}",
        w.contacts()
    );
    // Its 0.5 kg is now the arm's: the motors carry g(q) with it, to 1e-6 N·m.
    let mut loaded = spec.clone();
    loaded.payload += 0.5;
    let g_loaded = Dynamics::new(&loaded, &loaded.modes)
        .unwrap()
        .gravity_torques(w.q())
        .unwrap();
    let g_empty = Dynamics::new(&spec, &spec.modes)
        .unwrap()
        .gravity_torques(w.q())
        .unwrap();
    let theta1 = joint_torques(&mut w, 1)[1];
    assert!(
        (theta1 - g_loaded[1]).abs() < 1e-6,
        "θ₁ carries {theta1}, g with the bottle {}",
        g_loaded[1]
    );
    assert!((g_loaded[1] - g_empty[1]).abs() > 0.1);
    assert!((w.payload_kg() - spec.payload - 0.5).abs() < 1e-12);
    // Bend unit 2: the bottle goes along with the tool, at the grip it was taken with.
    let grip = w.movables()[0].center() - arm.ee(w.q(), &w.modes()).unwrap();
    assert!(grip.norm() < 0.03, "taken within reach: {grip:?}");
    let mut set = setpoints_of(&w, 2);
    let r_rev = spec.units[1].r_rev;
    for &i in &w.module(2).unwrap().bending.clone() {
        set[i].position_rad = r_rev * 0.8;
    }
    w.command_module(2, &set, ClutchRequest::Keep).unwrap();
    for _ in 0..3000 {
        w.step(1e-3).unwrap();
    }
    let ee_now = arm.ee(w.q(), &w.modes()).unwrap();
    let c = w.movables()[0].center();
    assert!(
        (c - ee_now - grip).norm() < 1e-9,
        "carried: {c:?} vs the tool {ee_now:?}"
    );
    assert!((ee_now - ee).norm() > 0.05, "the tool moved: {ee_now:?}");
    // Open: it drops onto the table's top (z = 0.15), its bottom resting there.
    let carried = w.movables()[0].center();
    w.command_gripper(0.085).unwrap();
    w.step(1e-3).unwrap();
    assert_eq!(w.gripper().unwrap().held, None);
    let c = w.movables()[0].center();
    assert!(
        (c.z - 0.06 - 0.15).abs() < 1e-12,
        "resting on the table: {c:?}"
    );
    assert!(
        (c.x - carried.x).abs() < 1e-6 && (c.y - carried.y).abs() < 1e-6,
        "{c:?} under {carried:?}"
    );
    assert!((w.payload_kg() - spec.payload).abs() < 1e-12);
}

#[test]
fn closing_on_nothing_holds_nothing() {
    let spec = two_units("BB", [0.0, 1.2, 0.0, 0.0]);
    let away = nalgebra::Vector3::new(0.5, 0.1, 0.2);
    let mut w = world(&spec).with_scene(&grasp_scene(&away)).unwrap();
    w.command_gripper(0.0).unwrap();
    for _ in 0..2000 {
        w.step(1e-3).unwrap();
    }
    let g = *w.gripper().unwrap();
    assert_eq!((g.held, g.width_m), (None, 0.0), "{g:?}");
    assert!((w.payload_kg() - spec.payload).abs() < 1e-12);
}

#[test]
fn setpoints_a_motor_cannot_follow_are_refused_and_the_arm_keeps_holding() {
    let spec = two_units("PP", [0.0, 1.0, 0.0, 1.0]);
    let mut w = world(&spec);
    let mut set = setpoints_of(&w, 1);
    set[0].position_rad = f64::NAN;
    let e = w.command_module(1, &set, ClutchRequest::Keep).unwrap_err();
    assert!(e.to_string().contains("motor 0 is not finite"), "{e}");
    for _ in 0..200 {
        w.step(1e-3).unwrap();
    }
    assert!(w.q()[0].abs() < 1e-6, "φ₁ held: {}", w.q()[0]);
    assert!(w.command_gripper(f64::INFINITY).is_err());
}

/// What a motor reports balances the rigid-body equation of its joint, with its own rotor
/// inertia and friction: `τ_m = ID(q, q̇, q̈)_φ + J q̈ + f q̇` along a tracked motion, read once
/// per 1 ms step as a driver reads it (the torque averaged over the step's substeps: the last
/// substep's alone falls short by about 0.3 N·m per rad/s here, since the error after each
/// setpoint step shrinks within the step).
#[test]
fn a_motors_reported_torque_balances_its_joints_dynamics_with_its_friction_and_rotor() {
    let spec = two_units("BB", [0.0, 0.3, 0.0, 0.4]);
    let mut settings = Settings::default();
    settings.motor.friction_nm_s_per_rad = 0.2;
    settings.motor.rotor_inertia_kgm2 = 0.03;
    let mut w = World::new(
        &spec,
        &[settings.clone(), settings],
        WorldOptions::default(),
    )
    .unwrap();
    let d = Dynamics::new(&spec, &spec.modes).unwrap();
    let base = w.module(1).unwrap().base;
    let mut r = pbt_world::ModuleReading::default();
    let mut prev = w.qd().to_vec();
    let (mut worst, mut sum, mut count): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for step in 0..6000 {
        let t = step as f64 * 1e-3;
        let mut sp = setpoints_of(&w, 1);
        sp[base] = Setpoint {
            mode: MotorMode::Position,
            position_rad: 0.8 * (1.3 * t).sin(),
            velocity_rad_s: 0.8 * 1.3 * (1.3 * t).cos(),
            ..Setpoint::default()
        };
        w.command_module(1, &sp, ClutchRequest::Keep).unwrap();
        w.step(1e-3).unwrap();
        w.read_module(1, &mut r).unwrap();
        let qd = w.qd().to_vec();
        let qdd: Vec<f64> = qd.iter().zip(&prev).map(|(a, b)| (a - b) / 1e-3).collect();
        prev.clone_from(&qd);
        if step > 500 {
            let tau = d.inverse_dynamics(w.q(), &qd, &qdd).unwrap();
            let e = r.motors[base].torque_nm - tau[0] - 0.03 * qdd[0] - 0.2 * qd[0];
            worst = worst.max(e.abs());
            sum += e * e;
            count += 1.0;
        }
    }
    // The motion's torque is about 0.3 N·m; a reading of the last substep missed by 0.2.
    assert!((sum / count).sqrt() < 0.005, "rms {}", (sum / count).sqrt());
    assert!(worst < 0.02, "worst {worst}");
}
