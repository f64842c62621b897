//! The broad phase (BVH over obstacle boxes, pruning by box gaps) changes nothing: with many
//! obstacles, `collides` and `clearance` equal a brute-force loop over every capsule and
//! obstacle.

use nalgebra::Vector3;
use pbt_collision::{CollisionModel, ModelOptions};
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, ModeString};
use pbt_scene::{Aabb, Object, Scene, Shape};

fn scene(count: usize, seed: u64) -> Scene {
    let mut rng = SplitMix64::new(seed);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
    let objects = (0..count)
        .map(|k| {
            let c = Vector3::new(u(-0.7, 0.7), u(-0.7, 0.7), u(-0.2, 0.8));
            let shape = if k % 2 == 0 {
                let h = Vector3::new(u(0.005, 0.04), u(0.005, 0.04), u(0.005, 0.04));
                Shape::Box(Aabb {
                    lo: c - h,
                    hi: c + h,
                })
            } else {
                Shape::Sphere {
                    center: c,
                    radius: u(0.005, 0.04),
                }
            };
            Object {
                name: format!("o{k}"),
                shape,
                mass: None,
            }
        })
        .collect();
    Scene {
        name: "cloud".into(),
        description: None,
        capsule_radius: Some(0.03),
        objects,
        regions: Vec::new(),
        nominals: Vec::new(),
        source: None,
    }
}

#[test]
fn broad_phase_agrees_with_brute_force() {
    let arm = ArmSpec::demo_two_units();
    let cloud = scene(300, 7);
    let model = CollisionModel::new(&arm, &cloud, ModelOptions::for_scene(&cloud)).unwrap();
    let mut checker = model.checker();
    let mut rng = SplitMix64::new(11);
    let (mut hits, mut misses) = (0, 0);
    for s in 0..400 {
        let modes: ModeString = ["BB", "BP", "PB", "PP"][s % 4].parse().unwrap();
        let (lo, hi) = arm.joint_ranges(&modes);
        let q: Vec<f64> = lo
            .iter()
            .zip(&hi)
            .map(|(a, b)| a + (b - a) * rng.next_f64())
            .collect();
        let caps = checker.capsules(&q, &modes).unwrap().to_vec();
        let mut brute_min = f64::INFINITY;
        let mut brute_any = false;
        for c in &caps {
            for o in model.obstacles() {
                let d = o.signed_distance(&c.a, &c.b) - c.radius;
                brute_min = brute_min.min(d);
                brute_any |= d <= 0.0;
            }
        }
        let hit = checker.collides(&q, &modes).unwrap();
        assert_eq!(hit.is_some(), brute_any, "q = {q:?} {modes}");
        if let Some(h) = hit {
            let c = caps.iter().find(|c| c.piece == h.piece).unwrap();
            assert!(model.obstacles()[h.object].distance(&c.a, &c.b) <= c.radius);
            hits += 1;
        } else {
            misses += 1;
        }
        let gap = checker.clearance(&q, &modes).unwrap().unwrap();
        assert_eq!(gap.distance, brute_min, "q = {q:?} {modes}");
    }
    // The cloud is dense enough to exercise both outcomes.
    assert!(hits > 20 && misses > 20, "{hits} hits, {misses} misses");
}
