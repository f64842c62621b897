//! Collision benchmarks: one full-arm check of the two-unit arm in the `table` scene (goal
//! ≤ 200 ns), clearance, and our segment–box distance against parry3d's on the same pairs in the
//! same run (with the ratio).
//!
//! `cargo bench -p pbt-collision` (criterion groups, then a summary table).

use criterion::Criterion;
use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::shape::{Cuboid, Segment};
use pbt_collision::distance::segment_aabb;
use pbt_collision::{ClearIkOptions, CollisionModel, ModelOptions};
use pbt_model::sampling::{sample_configurations, SplitMix64};
use pbt_model::{ArmSpec, ModeString};
use std::hint::black_box;
use std::time::Instant;

const N: usize = 1024;

fn table_model() -> CollisionModel {
    let scene = pbt_scene::reference("table").expect("reference scene");
    CollisionModel::new(
        &ArmSpec::demo_two_units(),
        &scene,
        ModelOptions::for_scene(&scene),
    )
    .expect("model")
}

/// Uniform samples of one mode string, the conventions' ranges (SplitMix64, seed 20240607).
fn samples(model: &CollisionModel, modes: &ModeString) -> Vec<Vec<f64>> {
    let (lo, hi) = model.arm().spec().joint_ranges(modes);
    sample_configurations(&lo, &hi, N, 20240607)
}

struct Pair {
    a: Vector3<f64>,
    b: Vector3<f64>,
    centre: Vector3<f64>,
    half: Vector3<f64>,
}

fn pairs() -> Vec<Pair> {
    let mut rng = SplitMix64::new(5);
    let mut v = |lo: f64, hi: f64| {
        Vector3::new(
            lo + (hi - lo) * rng.next_f64(),
            lo + (hi - lo) * rng.next_f64(),
            lo + (hi - lo) * rng.next_f64(),
        )
    };
    (0..N)
        .map(|_| Pair {
            a: v(-1.0, 1.0),
            b: v(-1.0, 1.0),
            centre: v(-0.5, 0.5),
            half: v(0.02, 0.4),
        })
        .collect()
}

fn pv(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn ours(p: &Pair) -> f64 {
    segment_aabb(&p.a, &p.b, &(p.centre - p.half), &(p.centre + p.half))
}

fn parry(p: &Pair) -> f64 {
    let seg = Segment::new(pv(&p.a), pv(&p.b));
    let at = Pose::from_translation(pv(&p.centre));
    parry3d_f64::query::distance(&Pose::IDENTITY, &seg, &at, &Cuboid::new(pv(&p.half)))
        .map_or(f64::NAN, |d| d.distance)
}

fn criterion_groups(c: &mut Criterion) {
    let model = table_model();
    let mut checker = model.checker();
    let bb: ModeString = "BB".parse().expect("modes");
    let qs = samples(&model, &bb);
    let mut k = 0;
    c.bench_function("collides_two_units_table_bb", |b| {
        b.iter(|| {
            k = (k + 1) % N;
            checker.collides(black_box(&qs[k]), &bb)
        })
    });
    c.bench_function("clearance_two_units_table_bb", |b| {
        b.iter(|| {
            k = (k + 1) % N;
            checker.clearance(black_box(&qs[k]), &bb)
        })
    });
    let ps = pairs();
    c.bench_function("segment_box_ours", |b| {
        b.iter(|| {
            k = (k + 1) % N;
            ours(black_box(&ps[k]))
        })
    });
    c.bench_function("segment_box_parry3d", |b| {
        b.iter(|| {
            k = (k + 1) % N;
            parry(black_box(&ps[k]))
        })
    });
}

/// ns per call over `iters` calls cycling through the inputs, best of 5 batches.
fn time_ns(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        for i in 0..iters {
            f(i % N);
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e9 / iters as f64);
    }
    best
}

fn summary() {
    println!("\n== summary (ns per call, best of 5 batches, {N} inputs cycled) ==");
    let model = table_model();
    let mut checker = model.checker();
    let mut sink = 0usize;
    for mode in ["BB", "BP", "PB", "PP"] {
        let modes: ModeString = mode.parse().expect("modes");
        let qs = samples(&model, &modes);
        let hits = qs
            .iter()
            .filter(|q| matches!(checker.collides(q, &modes), Ok(Some(_))))
            .count();
        let collides = time_ns(200_000, |i| {
            sink += usize::from(matches!(
                checker.collides(black_box(&qs[i]), &modes),
                Ok(Some(_))
            ));
        });
        let clearance = time_ns(100_000, |i| {
            sink += usize::from(matches!(
                checker.clearance(black_box(&qs[i]), &modes),
                Ok(Some(_))
            ));
        });
        let selfc = time_ns(100_000, |i| {
            sink += usize::from(matches!(
                checker.self_collides(black_box(&qs[i]), &modes),
                Ok(Some(_))
            ));
        });
        println!(
            "  two units {mode}, table: collides {collides:>6.1} ns ({:>4.1} % of samples collide), \
             clearance {clearance:>6.1} ns, self-collision {selfc:>6.1} ns",
            100.0 * hits as f64 / N as f64
        );
    }
    let folded = [0.0, std::f64::consts::PI, 0.0, std::f64::consts::PI];
    let pp: ModeString = "PP".parse().expect("modes");
    let free_check = time_ns(200_000, |_| {
        sink += usize::from(matches!(
            checker.collides(black_box(&folded), &pp),
            Ok(Some(_))
        ));
    });
    println!(
        "  two units PP folded (collision-free: every piece checked): collides {free_check:.1} ns"
    );
    let frames = time_ns(200_000, |_| {
        sink += checker
            .capsules(black_box(&folded), &pp)
            .map_or(0, |c| c.len());
    });
    println!("    of which FK of all frames + capsules: {frames:.1} ns");
    // The machine's load at the moment: FK alone, to compare with the kinematics bench's numbers.
    let mut buf = Vec::new();
    let fk_frames = time_ns(200_000, |_| {
        sink += model
            .arm()
            .frames_into(black_box(&folded), &pp, &mut buf)
            .map_or(0, |_| buf.len());
    });
    let fk_ee = time_ns(200_000, |_| {
        sink += model
            .arm()
            .ee(black_box(&folded), &pp)
            .map_or(0, |p| p.len());
    });
    println!(
        "    FK alone (pbt-kinematics): all frames {fk_frames:.1} ns, end effector {fk_ee:.1} ns"
    );

    let ps = pairs();
    let worst = ps
        .iter()
        .map(|p| (ours(p) - parry(p)).abs())
        .fold(0.0, f64::max);
    let mut acc = 0.0;
    let t_ours = time_ns(1_000_000, |i| acc += ours(black_box(&ps[i])));
    let t_parry = time_ns(200_000, |i| acc += parry(black_box(&ps[i])));
    println!(
        "  segment–box distance: ours {t_ours:.1} ns, parry3d-f64 0.31 {t_parry:.1} ns, \
         ours/parry = {:.3} (largest difference {worst:.1e} m over {N} pairs)",
        t_ours / t_parry
    );
    ik_summary(&model);
    black_box((sink, acc));
}

/// Clearance IK per target for the two-unit arm in `table` (goal < 20 µs): targets from
/// collision-free samples of each mode, solved in that mode and in every mode, against the
/// plain closed form (no scene) on the same targets.
fn ik_summary(model: &CollisionModel) {
    let options = ClearIkOptions::default();
    let mut checker = model.checker();
    for mode in ["BB", "PB", "BP", "PP"] {
        let modes: ModeString = mode.parse().expect("modes");
        let targets: Vec<Vector3<f64>> = samples(model, &modes)
            .into_iter()
            .filter(|q| matches!(checker.collides(q, &modes), Ok(None)))
            .filter_map(|q| model.arm().ee(&q, &modes).ok())
            .take(64)
            .collect();
        let per = |f: &mut dyn FnMut(&Vector3<f64>) -> usize| {
            let mut best = f64::INFINITY;
            let mut found = 0;
            for _ in 0..3 {
                let t = Instant::now();
                found = targets.iter().map(|x| f(black_box(x))).sum::<usize>();
                best = best.min(t.elapsed().as_secs_f64() * 1e6 / targets.len() as f64);
            }
            (best, found)
        };
        let (one, solved) = per(&mut |x| {
            model
                .ik_clear(x, Some(&modes), &options)
                .map_or(0, |s| usize::from(!s.is_empty()))
        });
        let (any, _) = per(&mut |x| model.ik_clear(x, None, &options).map_or(0, |s| s.len()));
        let (plain, _) = per(&mut |x| {
            model
                .arm()
                .ik_analytic(x, &modes, None)
                .map_or(0, |s| s.len())
        });
        println!(
            "  clearance IK two units {mode}, table ({} targets from free samples, {solved} solved): \
             {one:.1} µs per target in {mode}, {any:.1} µs over all four modes; plain closed form \
             {plain:.2} µs ({:.0}x)",
            targets.len(),
            one / plain
        );
    }
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    criterion_groups(&mut c);
    c.final_summary();
    summary();
}
