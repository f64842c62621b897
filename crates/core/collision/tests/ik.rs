//! Collision-free IK: targets that a sampled collision-free configuration is known to reach
//! must be solved; every returned configuration reaches the target, collides with nothing, and
//! its reported clearance is what dense sampling of its capsules measures.

use nalgebra::Vector3;
use pbt_collision::{ClearIkError, ClearIkOptions, CollisionModel, ModelOptions};
use pbt_model::sampling::sample_configurations;
use pbt_model::{ArmSpec, ModeString, Size};
use pbt_scene::{reference, Scene, Shape};
use std::f64::consts::PI;

fn model(scene: &Scene) -> CollisionModel {
    CollisionModel::new(
        &ArmSpec::demo_two_units(),
        scene,
        ModelOptions::for_scene(scene),
    )
    .unwrap()
}

/// Distance from a point to an axis-aligned box, by clamping (0 inside).
fn point_box(p: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>) -> f64 {
    let c = Vector3::new(
        p.x.clamp(lo.x, hi.x),
        p.y.clamp(lo.y, hi.y),
        p.z.clamp(lo.z, hi.z),
    );
    (p - c).norm()
}

/// Each capsule's smallest gap to the scene's boxes, from 2 000 points along its axis
/// (independent of the library's segment routines), sorted ascending.
fn sampled_gaps(model: &CollisionModel, scene: &Scene, q: &[f64], modes: &ModeString) -> Vec<f64> {
    let mut checker = model.checker();
    let caps = checker.capsules(q, modes).unwrap().to_vec();
    let mut gaps: Vec<f64> = caps
        .iter()
        .map(|c| {
            let mut best = f64::INFINITY;
            for o in &scene.objects {
                let Shape::Box(b) = &o.shape else {
                    panic!("boxes only")
                };
                for i in 0..=2000 {
                    let p = c.a + (c.b - c.a) * (i as f64 / 2000.0);
                    best = best.min(point_box(&p, &b.lo, &b.hi) - c.radius);
                }
            }
            best
        })
        .collect();
    gaps.sort_by(f64::total_cmp);
    gaps
}

/// Collision-free samples of `modes` in `scene` whose end effector lies in `region`.
fn reachable_targets(
    scene: &Scene,
    modes: &str,
    region: Option<&str>,
    count: usize,
) -> Vec<Vector3<f64>> {
    let model = model(scene);
    let modes: ModeString = modes.parse().unwrap();
    let (lo, hi) = ArmSpec::demo_two_units().joint_ranges(&modes);
    let lo = [-PI, lo[1], -PI, lo[3]];
    let hi = [PI, hi[1], PI, hi[3]];
    let region = region.map(|r| scene.region(r).unwrap());
    let mut checker = model.checker();
    let mut out = Vec::new();
    for q in sample_configurations(&lo, &hi, 20_000, 11) {
        if checker.collides(&q, &modes).unwrap().is_some() {
            continue;
        }
        let p = model.arm().ee(&q, &modes).unwrap();
        if region.is_none_or(|r| r.contains(&p)) {
            out.push(p);
            if out.len() == count {
                break;
            }
        }
    }
    assert_eq!(out.len(), count, "not enough samples");
    out
}

#[test]
fn targets_beyond_the_wall_are_solved_clear_of_it() {
    let scene = reference("table").unwrap();
    let model = model(&scene);
    let bb: ModeString = "BB".parse().unwrap();
    let options = ClearIkOptions::default();
    let mut checker = model.checker();
    for target in reachable_targets(&scene, "BB", Some("beyond wall, low"), 12) {
        let sols = model
            .ik_clear(&target, Some(&bb), &options)
            .unwrap_or_else(|e| panic!("{target:?}: {e}"));
        assert!(!sols.is_empty());
        for w in sols.windows(2) {
            assert!(w[0].gap() >= w[1].gap(), "sorted by clearance");
        }
        for s in &sols {
            let q = &s.solution.q;
            assert!((model.arm().ee(q, &bb).unwrap() - target).norm() < 1e-9);
            assert!(
                checker.collides(q, &bb).unwrap().is_none(),
                "{q:?} collides"
            );
            let claimed = s.clearance.unwrap().distance;
            assert!(claimed > 0.0);
            let sampled = sampled_gaps(&model, &scene, q, &bb);
            // Sampling only overestimates a true minimum, by less than half a step (0.5 mm).
            assert!(
                sampled[0] >= claimed - 1e-9 && sampled[0] <= claimed + 5e-4,
                "{claimed} vs {sampled:?}"
            );
            for (g, m) in s.gaps.iter().zip(&sampled) {
                assert!(
                    *m >= g - 1e-9 && *m <= g + 5e-4,
                    "{:?} vs {sampled:?}",
                    s.gaps
                );
            }
        }
    }
}

/// `a` better than `b` in the leximin order (smallest gap first, then the next, …), by more
/// than `margin` at the first piece where they differ.
fn leximin_better(a: &[f64], b: &[f64], margin: f64) -> Option<bool> {
    a.iter()
        .zip(b)
        .find(|(x, y)| (*x - *y).abs() > margin)
        .map(|(x, y)| x > y)
}

#[test]
fn the_search_raises_the_clearance_above_the_free_angles_default() {
    // In BB the free angle φ2 turns unit 2's bending plane, and unit 1 follows to keep the tip
    // on the target: the elbow swings towards or away from two posts beside the arm. (In PB and
    // BP the free angle only spins a unit about its own axis, which moves none of the axis
    // model's pieces.)
    let scene = pbt_scene::parse(
        "capsule_radius = 0.03\n\
         [[object]]\nname = \"post a\"\nbox = { lo = [0.15, 0.05, 0.0], hi = [0.2, 0.1, 0.6] }\n\
         [[object]]\nname = \"post b\"\nbox = { lo = [-0.2, 0.1, 0.0], hi = [-0.15, 0.15, 0.6] }\n",
        "posts.toml",
    )
    .unwrap();
    let model = model(&scene);
    let bb: ModeString = "BB".parse().unwrap();
    let mut raised = 0;
    let targets = reachable_targets(&scene, "BB", None, 10);
    let mut checker = model.checker();
    for target in &targets {
        let best = model
            .ik_clear(target, Some(&bb), &ClearIkOptions::default())
            .unwrap();
        let best = sampled_gaps(&model, &scene, &best[0].solution.q, &bb);
        // The plain closed form at its default free angle (φ2 = 0), collision-free ones only.
        let plain = model
            .arm()
            .ik_analytic(target, &bb, None)
            .unwrap_or_default();
        for s in plain
            .iter()
            .filter(|s| checker.collides(&s.q, &bb).unwrap().is_none())
        {
            let other = sampled_gaps(&model, &scene, &s.q, &bb);
            // Measured by sampling (0.5 mm resolution), never worse than the default.
            assert_ne!(
                leximin_better(&other, &best, 1e-3),
                Some(true),
                "{other:?} beats {best:?}"
            );
        }
        let plain_best = plain
            .iter()
            .filter(|s| checker.collides(&s.q, &bb).unwrap().is_none())
            .map(|s| sampled_gaps(&model, &scene, &s.q, &bb))
            .max_by(|a, b| match leximin_better(a, b, 0.0) {
                Some(true) => std::cmp::Ordering::Greater,
                Some(false) => std::cmp::Ordering::Less,
                None => std::cmp::Ordering::Equal,
            });
        if plain_best.is_none_or(|p| leximin_better(&best, &p, 1e-3) == Some(true)) {
            raised += 1;
        }
    }
    assert!(
        raised >= targets.len() / 2,
        "raised {raised} of {}",
        targets.len()
    );
}

#[test]
fn a_blocked_target_names_the_obstacle() {
    // Just behind the front wall at mid height: every mode's arm would pass through the wall.
    let scene = reference("table").unwrap();
    let model = model(&scene);
    let target = Vector3::new(0.30, 0.0, 0.20);
    match model.ik_clear(&target, None, &ClearIkOptions::default()) {
        Err(ClearIkError::Blocked { objects, tried, .. }) => {
            assert!(tried > 0);
            assert_eq!(objects[0].0, "front wall", "{objects:?}");
        }
        other => panic!("{other:?}"),
    }
    // Out of reach stays an IK error, with its own reason.
    let far = Vector3::new(2.0, 0.0, 0.0);
    assert!(matches!(
        model.ik_clear(&far, None, &ClearIkOptions::default()),
        Err(ClearIkError::Ik(_))
    ));
}

#[test]
fn numeric_null_space_search_for_three_units_stays_on_target_and_gains_clearance() {
    let scene = reference("table").unwrap();
    let arm = ArmSpec::from_units(
        "three",
        [Size::Large, Size::Medium, Size::Medium]
            .into_iter()
            .map(pbt_model::UnitSpec::from_size)
            .collect(),
    );
    let model = CollisionModel::new(&arm, &scene, ModelOptions::for_scene(&scene)).unwrap();
    let modes: ModeString = "BBB".parse().unwrap();
    let (lo, hi) = arm.joint_ranges(&modes);
    let mut checker = model.checker();
    let targets: Vec<Vector3<f64>> = sample_configurations(&lo, &hi, 400, 5)
        .into_iter()
        .filter(|q| checker.collides(q, &modes).unwrap().is_none())
        .map(|q| model.arm().ee(&q, &modes).unwrap())
        .take(5)
        .collect();
    assert_eq!(targets.len(), 5);
    let options = ClearIkOptions::default();
    let flat = ClearIkOptions {
        null_space_steps: 0,
        ..options.clone()
    };
    let mut gained = 0;
    for target in &targets {
        let sols = model.ik_clear(target, Some(&modes), &options).unwrap();
        for s in &sols {
            assert!(s.solution.residual_m <= 1e-5, "{}", s.solution.residual_m);
            assert!(checker.collides(&s.solution.q, &modes).unwrap().is_none());
        }
        // The same starts without the null-space steps: never better, mostly worse.
        let before = model.ik_clear(target, Some(&modes), &flat);
        if let Ok(before) = before {
            let better = leximin_better(&before[0].gaps, &sols[0].gaps, 1e-9);
            assert_ne!(
                better,
                Some(true),
                "{:?} beats {:?}",
                before[0].gaps,
                sols[0].gaps
            );
            if leximin_better(&sols[0].gaps, &before[0].gaps, 1e-3) == Some(true) {
                gained += 1;
            }
        } else {
            gained += 1;
        }
    }
    assert!(
        gained >= 3,
        "the null-space steps gained on {gained} of 5 targets"
    );
}
