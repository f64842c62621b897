//! One world step (1 ms of simulated time, 4 substeps) for the two-unit arm and for the UR5
//! with its PBT wrist, with contacts against a reference scene; baseline: one RK4 step of the
//! rigid bodies alone (`pbt-dynamics`), measured in the same run. Prints each as a share of
//! the 1 kHz budget.

use criterion::Criterion;
use pbt_dynamics::{Dynamics, Integrator};
use pbt_model::ArmSpec;
use pbt_world::{Settings, World, WorldOptions};
use std::hint::black_box;
use std::time::Instant;

/// (name, arm, scene, contact response).
type Case = (
    &'static str,
    ArmSpec,
    Option<pbt_scene::Scene>,
    pbt_world::ContactResponse,
);

fn arms() -> Vec<Case> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../configs/");
    let mut two = pbt_model::load(format!("{root}two_module_arm.toml")).expect("config");
    two.modes = "PB".parse().expect("modes");
    two.q0 = vec![0.3, 1.0, -0.4, 0.6];
    let wrist = pbt_model::load(format!("{root}pbt_wrist_ur5.toml")).expect("config");
    let table = pbt_scene::reference("table").expect("scene");
    // Bent into the table's front wall and held there: the penalty pushes every step.
    let mut pressed = two.clone();
    pressed.modes = "BB".parse().expect("modes");
    pressed.q0 = vec![0.0, 1.2, 0.0, 0.0];
    let mut wall = table.clone();
    wall.objects.retain(|o| o.name != "shelf");
    let stop = pbt_world::ContactResponse::Stop;
    vec![
        ("two units (PB)", two.clone(), None, stop),
        ("two units (PB), table contacts", two, Some(table), stop),
        (
            "two units (BB) pressed into the wall, penalty",
            pressed,
            Some(wall),
            pbt_world::ContactResponse::penalty(),
        ),
        ("UR5 + wrist (B)", wrist, None, stop),
    ]
}

fn world(
    spec: &ArmSpec,
    scene: Option<&pbt_scene::Scene>,
    contact: pbt_world::ContactResponse,
) -> World {
    let options = WorldOptions {
        contact,
        ..WorldOptions::default()
    };
    let w = World::new(spec, &[Settings::default()], options).expect("world");
    match scene {
        Some(s) => w.with_scene(s).expect("scene"),
        None => w,
    }
}

fn per_step_us(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..2000 {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e6 / 2000.0);
    }
    best
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    for (name, spec, scene, contact) in arms() {
        let mut w = world(&spec, scene.as_ref(), contact);
        c.bench_function(&format!("world step 1 ms, {name}"), |b| {
            b.iter(|| w.step(black_box(1e-3)).expect("step"))
        });
    }
    c.final_summary();
    println!("\nsummary (best of 5 × 2000 steps, same run):");
    for (name, spec, scene, contact) in arms() {
        let mut w = world(&spec, scene.as_ref(), contact);
        let step = per_step_us(|| w.step(black_box(1e-3)).expect("step"));
        let d = Dynamics::new(&spec, &spec.modes).expect("dynamics");
        let (mut q, mut qd) = (spec.q0.clone(), vec![0.0; spec.dof()]);
        let tau = d.gravity_torques(&q).expect("g");
        let rk4 = per_step_us(|| {
            d.step(Integrator::Rk4, &mut q, &mut qd, black_box(&tau), 1e-3)
                .expect("rk4")
        });
        println!(
            "  {name}: world step {step:.2} µs per 1 ms ({:.2} % of the 1 kHz budget; goal < 20 µs); \
             rigid-body RK4 step alone {rk4:.2} µs ({:.1}x)",
            step / 10.0,
            step / rk4
        );
    }
}
