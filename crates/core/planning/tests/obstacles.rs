//! Planning among obstacles: paths found where they exist, re-checked densely here by a
//! validator that shares nothing with the planner's edge checker (its own linear interpolation
//! at 1/4 of the resolution, `Checker::collides` on every state, θ = 0 at every switch, limits).

use pbt_collision::{CollisionModel, ModelOptions};
use pbt_kinematics::Arm;
use pbt_model::{ArmSpec, ModeString};
use pbt_planning::{plan_path, PathError, PathOptions, Planner, State};
use pbt_scene::reference;
use std::f64::consts::PI;

fn state(modes: &str, q: [f64; 4]) -> State {
    State {
        q: q.to_vec(),
        modes: modes.parse().unwrap(),
    }
}

fn model(scene: &str) -> CollisionModel {
    let scene = reference(scene).unwrap();
    CollisionModel::new(
        &ArmSpec::demo_two_units(),
        &scene,
        ModelOptions::for_scene(&scene),
    )
    .unwrap()
}

/// Dense re-check of a trajectory's waypoints (every ≤ 0.01 rad) and the states between them.
fn validate(model: &CollisionModel, waypoints: &[pbt_planning::Waypoint], clutch_s: f64) {
    let spec = model.arm().spec();
    let mut checker = model.checker();
    for w in waypoints.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert!(b.t >= a.t, "time runs forward");
        if a.modes != b.modes {
            assert_eq!(a.q, b.q, "a switch holds still");
            assert!(b.t - a.t >= clutch_s - 1e-12, "the clutch dwell");
            for i in 0..spec.n_units() {
                if a.modes.get(i) != b.modes.get(i) {
                    assert!(
                        a.q[spec.theta_index(i)].abs() < 1e-9,
                        "switch away from θ = 0"
                    );
                }
            }
            continue;
        }
        let step =
            a.q.iter()
                .zip(&b.q)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
        assert!(step <= 0.01 + 1e-12, "waypoints {step} rad apart");
        for k in 0..=4 {
            let s = k as f64 / 4.0;
            let q: Vec<f64> = a.q.iter().zip(&b.q).map(|(x, y)| x + (y - x) * s).collect();
            model.arm().check_limits(&q, &a.modes).unwrap();
            assert!(
                checker.collides(&q, &a.modes).unwrap().is_none(),
                "{q:?} {} collides",
                a.modes
            );
            assert!(checker.self_collides(&q, &a.modes).unwrap().is_none());
        }
    }
}

fn plan_and_validate(
    model: &CollisionModel,
    start: &State,
    goal: &State,
) -> pbt_planning::GeometricPath {
    let (path, stats) = plan_path(
        model,
        start,
        std::slice::from_ref(goal),
        &PathOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(stats.samples < 100_000);
    assert_eq!(path.states.first(), Some(start));
    assert_eq!(path.states.last(), Some(goal));
    let planner = Planner::new(Arm::new(model.arm().spec()));
    let traj = planner.time_path(&path).unwrap();
    let waypoints = traj.waypoints(0.01);
    validate(model, &waypoints, planner.options.clutch_time);
    assert_eq!(waypoints.last().unwrap().q, goal.q);
    path
}

#[test]
fn from_folded_over_the_table_wall_needs_both_units_to_bend() {
    // Folded in its box to reaching down behind the front wall (found by pbt ik --scene table).
    let m = model("table");
    let start = state("PP", [0.0, PI, 0.0, PI]);
    let goal = state("BB", [0.09345, 0.95162, -0.04525, 1.76230]);
    let path = plan_and_validate(&m, &start, &goal);
    assert_eq!(path.switches(), 2);
}

#[test]
fn the_tunnel_is_crossed_within_one_mode_when_it_can_be() {
    let m = model("tunnel");
    // Bent one way in the tunnel's plane to bent the other way, both in BP.
    let start = state("BP", [0.0, 1.2, 0.0, 1.0]);
    let goal = state("BP", [0.0, -1.2, 0.0, 1.0]);
    let path = plan_and_validate(&m, &start, &goal);
    assert_eq!(path.switches(), 0);
}

#[test]
fn the_same_seed_gives_the_same_path() {
    let m = model("table");
    let start = state("PP", [0.0, PI, 0.0, PI]);
    let goal = state("BB", [0.09345, 0.95162, -0.04525, 1.76230]);
    let a = plan_path(
        &m,
        &start,
        std::slice::from_ref(&goal),
        &PathOptions::default(),
    )
    .unwrap()
    .0;
    let b = plan_path(&m, &start, &[goal], &PathOptions::default())
        .unwrap()
        .0;
    assert_eq!(a, b);
}

#[test]
fn refusals_say_why() {
    let m = model("table");
    let start = state("PP", [0.0, PI, 0.0, PI]);
    // Stretched straight up: unit 2's lower link under the shelf.
    let into_shelf = state("BB", [0.0, 0.0, 0.0, 0.0]);
    match plan_path(&m, &start, &[into_shelf], &PathOptions::default()) {
        Err(PathError::GoalInCollision { what }) => assert!(what.contains("shelf"), "{what}"),
        other => panic!("{other:?}"),
    }
    match plan_path(
        &m,
        &state("BB", [0.0, 0.0, 0.0, 0.0]),
        std::slice::from_ref(&start),
        &PathOptions::default(),
    ) {
        Err(PathError::StartInCollision { what }) => assert!(what.contains("shelf"), "{what}"),
        other => panic!("{other:?}"),
    }
    let modes: ModeString = "PP".parse().unwrap();
    let beyond = State {
        q: vec![0.0, 4.0, 0.0, 0.0],
        modes,
    };
    assert!(matches!(
        plan_path(&m, &start, &[beyond], &PathOptions::default()),
        Err(PathError::Input { which: "goal", .. })
    ));
}
