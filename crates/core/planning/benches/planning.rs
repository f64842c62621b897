//! `cargo bench -p pbt-planning`: planning among obstacles for the two-unit arm on problem
//! families built from the reference scenes and random box clutter, start/goal pairs needing
//! 0, 1 and 2 mode switches (collision-free SplitMix64 samples). Pairs are screened for
//! connectivity by a 20× longer search; the ones it cannot solve count apart. Reported per
//! family: success on screened pairs, median / p95 planning time, path length, switches, and a
//! mode-blind planner (no switches allowed, the paper's setting) and the `rrt` crate's dual
//! RRT-Connect (fixed modes, the same collision checker) on the same pairs.

use pbt_collision::{CollisionModel, ModelOptions};
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, ModeString};
use pbt_planning::{plan_path, PathOptions, State};
use pbt_scene::Scene;
use std::time::{Duration, Instant};

const PAIRS: usize = 40;

fn clutter(seed: u64, boxes: usize) -> (Scene, String) {
    let mut text = String::from("name = \"clutter\"\ncapsule_radius = 0.03\n[[object]]\nname = \"floor\"\nbox = { lo = [-1, -1, -0.5], hi = [1, 1, -0.035] }\n");
    let mut rng = SplitMix64::new(seed);
    let mut u = |a: f64, b: f64| a + (b - a) * rng.next_f64();
    let mut k = 0;
    while k < boxes {
        let c = [u(-0.6, 0.6), u(-0.6, 0.6), u(0.0, 0.7)];
        if (c[0] * c[0] + c[1] * c[1]).sqrt() < 0.2 {
            continue; // keep the base's surroundings free
        }
        let h = [u(0.02, 0.08), u(0.02, 0.08), u(0.02, 0.08)];
        text.push_str(&format!(
            "[[object]]\nname = \"b{k}\"\nbox = {{ lo = [{}, {}, {}], hi = [{}, {}, {}] }}\n",
            c[0] - h[0],
            c[1] - h[1],
            c[2] - h[2],
            c[0] + h[0],
            c[1] + h[1],
            c[2] + h[2]
        ));
        k += 1;
    }
    (
        pbt_scene::parse(&text, "clutter.toml").expect("clutter scene"),
        text,
    )
}

/// A collision-free state in `modes`, drawn from `rng`.
fn free_state(model: &CollisionModel, modes: ModeString, rng: &mut SplitMix64) -> State {
    let (lo, hi) = model.arm().spec().joint_ranges(&modes);
    let mut checker = model.checker();
    loop {
        let q: Vec<f64> = lo
            .iter()
            .zip(&hi)
            .map(|(a, b)| a + (b - a) * rng.next_f64())
            .collect();
        let clear = checker.collides(&q, &modes).ok().flatten().is_none()
            && checker.self_collides(&q, &modes).ok().flatten().is_none();
        if clear {
            return State { q, modes };
        }
    }
}

/// The `rrt` crate's dual RRT-Connect on the same checker, fixed modes. It checks nodes only,
/// so its extension is the edge resolution (0.01 rad) for paths valid by the same rule.
fn rrt_crate(model: &CollisionModel, start: &State, goal: &State) -> bool {
    let (lo, hi) = model.arm().spec().joint_ranges(&start.modes);
    let rng = std::cell::RefCell::new(SplitMix64::new(5));
    let checker = std::cell::RefCell::new(model.checker());
    let modes = start.modes;
    let deadline = Instant::now() + Duration::from_secs(2);
    let is_free = |q: &[f64]| {
        let mut c = checker.borrow_mut();
        Instant::now() < deadline
            && c.collides(q, &modes).ok().flatten().is_none()
            && c.self_collides(q, &modes).ok().flatten().is_none()
    };
    let sample = || {
        let mut r = rng.borrow_mut();
        lo.iter()
            .zip(&hi)
            .map(|(a, b)| a + (b - a) * r.next_f64())
            .collect::<Vec<f64>>()
    };
    rrt::dual_rrt_connect(&start.q, &goal.q, is_free, sample, 0.01, 20_000).is_ok()
}

fn modes(s: &str) -> ModeString {
    s.parse().expect("modes")
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let arm = ArmSpec::demo_two_units();
    let mut scenes: Vec<Scene> = ["free", "tunnel", "table"]
        .iter()
        .map(|n| pbt_scene::reference(n).expect("scene"))
        .collect();
    let (clutter_scene, clutter_text) = clutter(3, 12);
    scenes.push(clutter_scene);
    // Other planners read the clutter scene from a file next to the exported pairs.
    let clutter_file = std::env::var_os("PBT_PLAN_PAIRS").map(|p| {
        let f = std::path::PathBuf::from(p).with_extension("clutter.toml");
        std::fs::write(&f, &clutter_text).expect("write the clutter scene");
        f.to_string_lossy().into_owned()
    });
    // (label, start modes, goal modes, switches at least)
    let kinds = [
        ("0 switches", "BB", "BB"),
        ("1 switch", "PB", "BB"),
        ("2 switches", "PP", "BB"),
    ];
    let normal = PathOptions::default();
    let screen = PathOptions {
        max_samples: 20 * normal.max_samples,
        time_budget: Duration::from_secs(20),
        ..normal.clone()
    };
    let blind = PathOptions {
        max_switches: Some(0),
        ..normal.clone()
    };
    // Fixed-mode pairs for other planners on the same checker (tools/ompl-bench).
    let mut exported = Vec::new();
    println!("two-unit arm, {PAIRS} pairs per row, release build; times per query");
    println!(
        "{:<8} {:<11} {:>9} {:>8} {:>10} {:>10} {:>9} {:>8}   mode-blind (0 switches allowed)",
        "scene", "pairs", "screened", "success", "median", "p95", "length", "switch"
    );
    for scene in &scenes {
        let model =
            CollisionModel::new(&arm, scene, ModelOptions::for_scene(scene)).expect("model");
        for (label, from, to) in kinds {
            let mut rng = SplitMix64::new(17);
            let (mut solved, mut screened) = (0, 0);
            let (mut times, mut lengths, mut switches) = (Vec::new(), Vec::new(), Vec::new());
            let (mut blind_ok, mut blind_times) = (0, Vec::new());
            let (mut rrt_ok, mut rrt_times) = (0, Vec::new());
            for _ in 0..PAIRS {
                let start = free_state(&model, modes(from), &mut rng);
                let goal = free_state(&model, modes(to), &mut rng);
                let goals = std::slice::from_ref(&goal);
                if plan_path(&model, &start, goals, &screen).is_err() {
                    continue;
                }
                screened += 1;
                let t = Instant::now();
                let r = plan_path(&model, &start, goals, &normal);
                let dt = t.elapsed().as_secs_f64() * 1e6;
                if from == to {
                    let file = match (&clutter_file, scene.name.as_str()) {
                        (Some(f), "clutter") => f.clone(),
                        _ => scene.name.clone(),
                    };
                    exported.push(serde_json::json!({
                        "scene": scene.name, "scene_file": file, "modes": from, "start": start.q, "goal": goal.q,
                        "ours_us": r.is_ok().then_some(dt),
                    }));
                }
                if let Ok((path, _)) = r {
                    solved += 1;
                    times.push(dt);
                    lengths.push(path.length());
                    switches.push(path.switches() as f64);
                }
                if from == to {
                    let t = Instant::now();
                    if plan_path(&model, &start, goals, &blind).is_ok() {
                        blind_ok += 1;
                        blind_times.push(t.elapsed().as_secs_f64() * 1e6);
                    }
                    let t = Instant::now();
                    if rrt_crate(&model, &start, &goal) {
                        rrt_ok += 1;
                        rrt_times.push(t.elapsed().as_secs_f64() * 1e6);
                    }
                }
            }
            let blind_text = if from == to {
                format!(
                    "{blind_ok}/{screened} solved, median {:.0} µs; rrt 0.7 crate {rrt_ok}/{screened}, median {:.0} µs",
                    percentile(&mut blind_times, 0.5),
                    percentile(&mut rrt_times, 0.5)
                )
            } else {
                "cannot change modes".into()
            };
            println!(
                "{:<8} {:<11} {:>9} {:>7.0}% {:>8.0}µs {:>8.0}µs {:>8.2}r {:>8.1}   {blind_text}",
                scene.name,
                label,
                format!("{screened}/{PAIRS}"),
                100.0 * solved as f64 / screened.max(1) as f64,
                percentile(&mut times, 0.5),
                percentile(&mut times, 0.95),
                percentile(&mut lengths, 0.5),
                percentile(&mut switches, 0.5),
            );
        }
    }
    if let Some(path) = std::env::var_os("PBT_PLAN_PAIRS") {
        let text = serde_json::to_string(&exported).expect("pairs as JSON");
        std::fs::write(&path, text).expect("write PBT_PLAN_PAIRS");
        println!(
            "fixed-mode pairs and our times written to {}",
            path.to_string_lossy()
        );
    }
}
