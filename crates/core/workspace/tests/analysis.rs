//! The analysis against what can be derived by hand, and its invariances.

use pbt_collision::{CollisionModel, ModelOptions};
use pbt_model::{ArmSpec, ModeString};
use pbt_scene::reference;
use pbt_workspace::{analyse, ranges, Options, Sampling, Subject, WorkspaceError};
use std::f64::consts::PI;

fn model(arm: &ArmSpec, scene: &str) -> (CollisionModel, pbt_scene::Scene) {
    let scene = reference(scene).unwrap();
    let m = CollisionModel::new(arm, &scene, ModelOptions::for_scene(&scene)).unwrap();
    (m, scene)
}

/// PP in free space: the tool moves only along the base axis, z = t1 + t2 + 2 l1 c1 + 2 l2 c2
/// with c = cos(θ/2) ∈ (0, 1], i.e. z ∈ (0.11, 0.63]: voxels 5 … 31 of one column, one
/// component, nothing collides, and J has rank 1 so every w is 0.
#[test]
fn pp_in_free_space_is_one_column_of_voxels_with_zero_manipulability() {
    let (m, scene) = model(&ArmSpec::demo_two_units(), "free");
    let options = Options {
        keep_points: true,
        ..Options::default()
    };
    let s = analyse(
        &m,
        &scene,
        &Subject::Units("PP".parse().unwrap()),
        &options,
        &|_| {},
    )
    .unwrap();
    assert_eq!((s.n_samples, s.n_free), (30_000, 30_000));
    assert!(s.points.iter().all(|p| p.p[0] == 0.0 && p.p[1] == 0.0));
    assert!(s
        .points
        .iter()
        .all(|p| p.p[2] > 0.11 - 1e-12 && p.p[2] <= 0.63));
    assert_eq!((s.voxels, s.components, s.largest_component), (27, 1, 27));
    assert_eq!(s.w_hist[0], 30_000);
    assert!(s.regions.is_empty());
}

#[test]
fn every_thread_count_gives_the_same_statistics() {
    let (m, scene) = model(&ArmSpec::demo_two_units(), "tunnel");
    let options = Options {
        samples: 6_000,
        keep_points: true,
        ..Options::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            analyse(
                &m,
                &scene,
                &Subject::Units("BP".parse().unwrap()),
                &options,
                &|_| {},
            )
            .unwrap()
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(5));
    assert_eq!(one.w_hist.iter().sum::<usize>(), one.n_free);
    // Progress adds up to the samples drawn.
    let done = std::sync::atomic::AtomicU64::new(0);
    let sub = Subject::Units("BB".parse().unwrap());
    analyse(&m, &scene, &sub, &options, &|n| {
        done.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.into_inner(), 6_000);
}

#[test]
fn ranges_follow_the_conventions_and_the_nominal() {
    let arm = ArmSpec::demo_two_units();
    let pb: ModeString = "PB".parse().unwrap();
    let (lo, hi) = ranges(&arm, &Subject::Units(pb), &Sampling::Uniform).unwrap();
    assert_eq!(lo, vec![-PI, 0.0, -PI, -2.0]);
    assert_eq!(hi, vec![PI, PI, PI, 2.0]);
    let wrist = pbt_model::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../configs/pbt_wrist_ur5.toml"
    ))
    .unwrap();
    let scene = reference("cavity_open").unwrap();
    let n = scene.nominal("over_gap").unwrap().clone();
    let focused = Sampling::Focused(n.clone());
    let (lo, hi) = ranges(&wrist, &Subject::Units("B".parse().unwrap()), &focused).unwrap();
    assert_eq!(lo.len(), 8);
    for j in 0..6 {
        assert!((lo[j] - (n.q[j] - n.spread[j])).abs() < 1e-15);
        assert!((hi[j] - (n.q[j] + n.spread[j])).abs() < 1e-15);
    }
    assert_eq!((lo[6], hi[6], lo[7], hi[7]), (-PI, PI, -2.0, 2.0));
    let (lo, _) = ranges(&wrist, &Subject::Host, &Sampling::Uniform).unwrap();
    assert_eq!(lo.len(), 6, "the host alone draws its own 6 joints");
    assert!(matches!(
        ranges(&arm, &Subject::Host, &Sampling::Uniform),
        Err(WorkspaceError::NoHost)
    ));
    assert!(matches!(
        ranges(
            &arm,
            &Subject::Units("B".parse().unwrap()),
            &Sampling::Uniform
        ),
        Err(WorkspaceError::Modes { .. })
    ));
}

/// The host alone over the cavity: its flange counts in `cavity` only when it is inside the box
/// and no UR5 link touches anything; the unit's joints play no part.
#[test]
fn host_alone_ignores_the_units() {
    let wrist = pbt_model::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../configs/pbt_wrist_ur5.toml"
    ))
    .unwrap();
    let mut bent = wrist.clone();
    bent.modes = "P".parse().unwrap();
    let options = Options {
        samples: 3_000,
        ..Options::default()
    };
    let (a, scene) = model(&wrist, "cavity_compact");
    let (b, _) = model(&bent, "cavity_compact");
    let host_a = analyse(&a, &scene, &Subject::Host, &options, &|_| {}).unwrap();
    let host_b = analyse(&b, &scene, &Subject::Host, &options, &|_| {}).unwrap();
    assert_eq!(host_a, host_b);
    assert!(host_a.n_free > 0 && host_a.n_free < 3_000);
}
