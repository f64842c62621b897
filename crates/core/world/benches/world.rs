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

fn arms() -> Vec<(&'static str, ArmSpec, Option<pbt_scene::Scene>)> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../configs/");
    let mut two = pbt_model::load(format!("{root}two_module_arm.toml")).expect("config");
    two.modes = "PB".parse().expect("modes");
    two.q0 = vec![0.3, 1.0, -0.4, 0.6];
    let wrist = pbt_model::load(format!("{root}pbt_wrist_ur5.toml")).expect("config");
    let table = pbt_scene::reference("table").expect("scene");
    vec![
        ("two units (PB)", two.clone(), None),
        ("two units (PB), table contacts", two, Some(table)),
        ("UR5 + wrist (B)", wrist, None),
    ]
}

fn world(spec: &ArmSpec, scene: Option<&pbt_scene::Scene>) -> World {
    let w = World::new(spec, &[Settings::default()], WorldOptions::default()).expect("world");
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
    for (name, spec, scene) in arms() {
        let mut w = world(&spec, scene.as_ref());
        c.bench_function(&format!("world step 1 ms, {name}"), |b| {
            b.iter(|| w.step(black_box(1e-3)).expect("step"))
        });
    }
    c.final_summary();
    println!("\nsummary (best of 5 × 2000 steps, same run):");
    for (name, spec, scene) in arms() {
        let mut w = world(&spec, scene.as_ref());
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
