//! `cargo bench -p pbt-workspace`: 30 000 samples × 4 modes of the reference two-unit arm in
//! `table` on one thread and on every core (same results, checked), and the per-sample parts
//! (FK + collision check alone) as the baseline the full analysis is compared with.

use criterion::{criterion_group, criterion_main, Criterion};
use pbt_collision::{CollisionModel, ModelOptions};
use pbt_model::{ArmSpec, ModeString};
use pbt_workspace::{analyse, ranges, Options, Sampling, Stats, Subject};
use std::hint::black_box;
use std::time::Instant;

fn all_modes(model: &CollisionModel, scene: &pbt_scene::Scene, threads: usize) -> Vec<Stats> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        ModeString::enumerate(2)
            .into_iter()
            .map(|m| {
                analyse(
                    model,
                    scene,
                    &Subject::Units(m),
                    &Options::default(),
                    &|_| {},
                )
                .unwrap()
            })
            .collect()
    })
}

fn bench(c: &mut Criterion) {
    let scene = pbt_scene::reference("table").unwrap();
    let arm = ArmSpec::demo_two_units();
    let model = CollisionModel::new(&arm, &scene, ModelOptions::for_scene(&scene)).unwrap();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert_eq!(
        all_modes(&model, &scene, 1),
        all_modes(&model, &scene, cores)
    );

    let mut g = c.benchmark_group("workspace table 30000 x 4 modes");
    g.sample_size(10);
    g.bench_function("1 thread", |b| {
        b.iter(|| black_box(all_modes(&model, &scene, 1)))
    });
    g.bench_function(format!("{cores} threads"), |b| {
        b.iter(|| black_box(all_modes(&model, &scene, cores)))
    });
    g.finish();

    // Ratios in this run: the analysis against its collision checks alone (one thread).
    // The same configurations' checks, drawn per mode with the analysis's ranges.
    let per_mode: Vec<(ModeString, Vec<Vec<f64>>)> = ModeString::enumerate(2)
        .into_iter()
        .map(|m| {
            let (lo, hi) = ranges(&arm, &Subject::Units(m), &Sampling::Uniform).unwrap();
            (
                m,
                pbt_model::sampling::sample_configurations(&lo, &hi, 30_000, 20240607),
            )
        })
        .collect();
    let mut checker = model.checker();
    let t = Instant::now();
    for (modes, qs) in &per_mode {
        for q in qs {
            black_box(checker.collides(q, modes).unwrap());
        }
    }
    let checks = t.elapsed();
    let t = Instant::now();
    black_box(all_modes(&model, &scene, 1));
    let one = t.elapsed();
    let t = Instant::now();
    black_box(all_modes(&model, &scene, cores));
    let many = t.elapsed();
    println!(
        "120 000 collision checks alone {:.1} ms; full analysis 1 thread {:.1} ms ({:.2}x the checks), {cores} threads {:.1} ms (speed-up {:.2}x)",
        checks.as_secs_f64() * 1e3,
        one.as_secs_f64() * 1e3,
        one.as_secs_f64() / checks.as_secs_f64(),
        many.as_secs_f64() * 1e3,
        one.as_secs_f64() / many.as_secs_f64()
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
