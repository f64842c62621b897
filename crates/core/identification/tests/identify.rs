//! Base parameters, identification and excitation on synthetic data whose true parameters
//! are known: the torques of a perturbed arm (masses and inertias ±20 %, friction, a payload)
//! along an excitation, with and without sensor noise.

use pbt_dynamics::{Dynamics, ParameterKind, Regressor};
use pbt_identification::{
    identify, optimise, payload, trajectory_condition, BaseParameters, Butterworth, Fourier,
    Limits, Options, Prepared, Recording, Search,
};
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, ModeString, Size, UnitSpec};

fn two_units() -> ArmSpec {
    let mut spec = ArmSpec::from_units(
        "two",
        vec![
            UnitSpec::from_size(Size::Large),
            UnitSpec::from_size(Size::Medium),
        ],
    );
    spec.tool_offset = 0.05;
    spec
}

fn modes(s: &str) -> ModeString {
    s.parse().unwrap()
}

fn all_rows(n: usize) -> Vec<usize> {
    (0..n).collect()
}

/// The true arm: every inertial parameter of the model scaled by 0.8–1.2, joint terms added.
fn truth(r: &Regressor, seed: u64) -> Vec<f64> {
    let mut rng = SplitMix64::new(seed);
    r.layout()
        .iter()
        .zip(r.parameters())
        .map(|(p, &v)| match p.kind {
            ParameterKind::Joint { field: 0, .. } => 0.01 + 0.02 * rng.next_f64(),
            ParameterKind::Joint { field: 1, .. } => 0.3 + 0.5 * rng.next_f64(),
            ParameterKind::Joint { .. } => 0.1 + 0.2 * rng.next_f64(),
            _ => v * (0.8 + 0.4 * rng.next_f64()),
        })
        .collect()
}

fn excitation(n: usize, center: &[f64], seed: u64) -> Fourier {
    let mut rng = SplitMix64::new(seed);
    let mut f = Fourier {
        period_s: 5.0,
        q0: center.to_vec(),
        a: vec![vec![0.0; 4]; n],
        b: vec![vec![0.0; 4]; n],
    };
    for j in 0..n {
        for l in 1..4 {
            f.a[j][l] = 0.25 * (rng.next_f64() - 0.5);
            f.b[j][l] = 0.25 * (rng.next_f64() - 0.5);
        }
        f.a[j][0] = -f.a[j][1..].iter().sum::<f64>();
        f.b[j][0] = -(1..4).map(|l| (l + 1) as f64 * f.b[j][l]).sum::<f64>();
    }
    f
}

fn times(y: &nalgebra::DMatrix<f64>, pi: &[f64]) -> Vec<f64> {
    (y * nalgebra::DVector::from_column_slice(pi))
        .iter()
        .copied()
        .collect()
}

#[test]
fn the_base_parameters_reproduce_every_torque_of_any_parameters() {
    let spec = two_units();
    let mut rng = SplitMix64::new(3);
    for m in ["PP", "PB", "BP", "BB"] {
        let d = Dynamics::new(&spec, &modes(m)).unwrap();
        let r = Regressor::new(&d);
        let base = BaseParameters::find(&r, &spec, &modes(m), &all_rows(4), 200, 7).unwrap();
        assert!(base.len() < r.len(), "{m}: {} of {}", base.len(), r.len());
        assert_eq!(base.len() + base.dependent.len(), r.len());
        for _ in 0..10 {
            let pi: Vec<f64> = (0..r.len()).map(|_| rng.next_f64() * 4.0 - 2.0).collect();
            let beta = base.beta(&pi);
            let q: Vec<f64> = vec![0.3, 0.2 + rng.next_f64(), -0.4, 0.3 + rng.next_f64()];
            let qd: Vec<f64> = (0..4).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
            let qdd: Vec<f64> = (0..4).map(|_| rng.next_f64() * 4.0 - 2.0).collect();
            let y = r.compute(&q, &qd, &qdd).unwrap();
            let full = times(&y, &pi);
            let reduced: Vec<f64> = (0..4)
                .map(|i| {
                    base.independent
                        .iter()
                        .zip(&beta)
                        .map(|(&c, b)| y[(i, c)] * b)
                        .sum()
                })
                .collect();
            for (a, b) in full.iter().zip(&reduced) {
                assert!(
                    (a - b).abs() < 1e-8 * (1.0 + a.abs()),
                    "{m}: {full:?} vs {reduced:?}"
                );
            }
            // Completing β with any prior gives back β.
            let prior: Vec<f64> = (0..r.len()).map(|_| rng.next_f64()).collect();
            let again = base.beta(&base.complete(&beta, &prior));
            for (a, b) in again.iter().zip(&beta) {
                assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()));
            }
        }
    }
}

/// Exact q, q̇, q̈ and τ of the true arm along `f`, sampled at `rate` for `seconds`.
fn synthetic(r: &Regressor, pi: &[f64], f: &Fourier, rate: f64, seconds: f64) -> Prepared {
    let count = (rate * seconds) as usize;
    let mut data = Prepared {
        t: vec![],
        q: vec![],
        qd: vec![],
        qdd: vec![],
        tau: vec![],
    };
    for i in 0..count {
        let t = i as f64 / rate;
        let (q, qd, qdd) = f.eval(t);
        let tau = times(&r.compute(&q, &qd, &qdd).unwrap(), pi);
        data.t.push(t);
        data.q.push(q);
        data.qd.push(qd);
        data.qdd.push(qdd);
        data.tau.push(tau);
    }
    data
}

#[test]
fn noiseless_torques_give_the_true_base_parameters() {
    let spec = two_units();
    for m in ["PB", "BB"] {
        let d = Dynamics::new(&spec, &modes(m)).unwrap();
        let r = Regressor::new(&d);
        let base = BaseParameters::find(&r, &spec, &modes(m), &all_rows(4), 200, 7).unwrap();
        let pi = truth(&r, 11);
        let data = synthetic(
            &r,
            &pi,
            &excitation(4, &[0.0, 0.8, 0.0, 0.6], 5),
            200.0,
            20.0,
        );
        let id = identify(&r, &base, &data, r.parameters(), &Options::default()).unwrap();
        let want = base.beta(&pi);
        for (i, (got, w)) in id.beta.iter().zip(&want).enumerate() {
            assert!(
                (got - w).abs() <= 1e-6 * (1.0 + w.abs()),
                "{m}: {}: {got} vs {w}",
                base.describe(&r, i)
            );
        }
        // The completed π predicts the torques of the truth.
        let (q, qd, qdd) = (&data.q[500], &data.qd[500], &data.qdd[500]);
        let y = r.compute(q, qd, qdd).unwrap();
        let (a, b) = (times(&y, &id.pi), times(&y, &pi));
        for (x, z) in a.iter().zip(&b) {
            assert!((x - z).abs() < 1e-6 * (1.0 + z.abs()), "{a:?} vs {b:?}");
        }
        assert!(id.condition.is_finite() && id.condition > 1.0);
    }
}

#[test]
fn noisy_sensors_give_unbiased_parameters_gravity_within_two_percent_friction_within_five() {
    let spec = two_units();
    let m = modes("BB");
    let d = Dynamics::new(&spec, &m).unwrap();
    let r = Regressor::new(&d);
    let base = BaseParameters::find(&r, &spec, &m, &all_rows(4), 200, 7).unwrap();
    let pi = truth(&r, 23);
    let f = excitation(4, &[0.0, 0.8, 0.0, 0.6], 9);
    let clean = synthetic(&r, &pi, &f, 1000.0, 20.0);
    // Encoders with 2e-4 rad noise, velocities with 5e-3 rad/s, torques with 0.05 N·m.
    let mut rng = SplitMix64::new(77);
    let noisy = |x: &[Vec<f64>], s: f64, rng: &mut SplitMix64| -> Vec<Vec<f64>> {
        x.iter()
            .map(|v| v.iter().map(|a| a + s * rng.gaussian()).collect())
            .collect()
    };
    let rec = Recording {
        t: clean.t.clone(),
        q: noisy(&clean.q, 2e-4, &mut rng),
        qd: Some(noisy(&clean.qd, 5e-3, &mut rng)),
        tau: noisy(&clean.tau, 0.05, &mut rng),
    };
    let data = rec.prepare(4.0).unwrap();
    let id = identify(&r, &base, &data, r.parameters(), &Options::default()).unwrap();
    let want = base.beta(&pi);
    let mut gravity = 0;
    for (i, &w) in want.iter().enumerate() {
        let (got, s) = (id.beta[i], id.std[i]);
        let name = base.describe(&r, i);
        // Unbiased: every estimate within 4 of its standard deviations of the truth (a
        // poorly excited inertia has a large σ, and says so).
        assert!(
            (got - w).abs() < 4.0 * s + 1e-9,
            "{name}: {got} vs {w} (σ {s})"
        );
        // Masses and first moments (what gravity shows) within 2 %, friction within 5 %.
        match r.layout()[base.independent[i]].kind {
            ParameterKind::Body { field: 0..=3, .. } if w.abs() > 1e-3 => {
                gravity += 1;
                assert!(
                    (got - w).abs() < 0.02 * w.abs(),
                    "{name}: {got} vs {w} (σ {s})"
                );
            }
            ParameterKind::Joint { field: 1 | 2, .. } => {
                assert!(
                    (got - w).abs() < 0.05 * w.abs(),
                    "{name}: {got} vs {w} (σ {s})"
                );
            }
            _ => {}
        }
    }
    assert!(gravity >= 2, "{gravity} gravity parameters");
    // What is left is the torque sensors' noise (0.05 N·m), nothing the model misses.
    for (j, res, tau) in &id.residual {
        assert!(
            (res - 0.05).abs() < 0.005,
            "joint {j}: residual {res} N·m of {tau}"
        );
    }
}

#[test]
fn a_payload_is_estimated_from_a_few_seconds_within_five_percent() {
    let mut spec = two_units();
    spec.payload = 0.8;
    let m = modes("BB");
    let d = Dynamics::new(&spec, &m).unwrap();
    let f = excitation(4, &[0.0, 0.8, 0.0, 0.6], 4);
    let mut rng = SplitMix64::new(5);
    let mut rec = Recording::default();
    for i in 0..3000 {
        let t = i as f64 / 1000.0;
        let (q, qd, qdd) = f.eval(t);
        let tau = d.inverse_dynamics(&q, &qd, &qdd).unwrap();
        rec.t.push(t);
        rec.q
            .push(q.iter().map(|x| x + 2e-4 * rng.gaussian()).collect());
        rec.tau
            .push(tau.iter().map(|x| x + 0.05 * rng.gaussian()).collect());
    }
    let data = rec.prepare(8.0).unwrap();
    let est = payload(&spec, &m, &data, &[1, 3], 100, &|_, _| 0.0).unwrap();
    assert!((est.mass_kg - 0.8).abs() < 0.04, "{est:?}");
    assert!(est.std_kg < 0.04, "{est:?}");
}

#[test]
fn butterworth_passes_dc_halves_at_the_cutoff_and_keeps_the_phase() {
    let f = Butterworth::new(10.0, 1000.0).unwrap();
    let one = f.filtfilt(&vec![3.0; 500]);
    assert!(one.iter().all(|x| (x - 3.0).abs() < 1e-12));
    let sine = |hz: f64| -> Vec<f64> {
        (0..4000)
            .map(|i| (std::f64::consts::TAU * hz * i as f64 / 1000.0).sin())
            .collect()
    };
    let at_cut = f.filtfilt(&sine(10.0));
    let amp = at_cut[1000..3000].iter().cloned().fold(0.0, f64::max);
    // Each pass: 1/√2 at the cutoff; forward and backward: 1/2.
    assert!((amp - 0.5).abs() < 0.01, "{amp}");
    let slow = f.filtfilt(&sine(1.0));
    let raw = sine(1.0);
    let worst = (500..3500)
        .map(|i| (slow[i] - raw[i]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 2e-3, "a 1 Hz sine moved by {worst}");
    assert!(Butterworth::new(600.0, 1000.0).is_err());
}

#[test]
fn the_optimised_excitation_keeps_its_limits_starts_at_rest_and_beats_a_naive_one() {
    let spec = two_units();
    let m = modes("BB");
    let d = Dynamics::new(&spec, &m).unwrap();
    let r = Regressor::new(&d);
    let base = BaseParameters::find(&r, &spec, &m, &all_rows(4), 200, 7).unwrap();
    let (lo, hi) = spec.joint_ranges(&m);
    let limits = Limits {
        lo: lo.clone(),
        hi: hi.clone(),
        margin: 0.1,
        qd_max: vec![1.5; 4],
        qdd_max: vec![4.0; 4],
        moving: vec![true; 4],
    };
    let center = [0.0, 0.5, 0.0, 0.5];
    let search = Search {
        period_s: 8.0,
        harmonics: 4,
        grid: 60,
        iterations: 120,
        seed: 3,
    };
    let mut torque_checks = 0;
    let ex = optimise(&r, &base, &center, &limits, &search, &mut |q, qd, qdd| {
        torque_checks += 1;
        let tau = d.inverse_dynamics(q, qd, qdd).unwrap();
        (tau[1].abs() > 30.0).then(|| format!("θ1 torque {:.1} N·m", tau[1]))
    })
    .unwrap();
    assert!(torque_checks > 0);
    assert!(ex.feasible > 0 && ex.feasible <= ex.tried);
    let f = &ex.fourier;
    let (_, qd0, qdd0) = f.eval(0.0);
    assert!(
        qd0.iter().chain(&qdd0).all(|x| x.abs() < 1e-12),
        "{qd0:?} {qdd0:?}"
    );
    for i in 0..=2000 {
        let (q, qd, qdd) = f.eval(f.period_s * i as f64 / 2000.0);
        for j in 0..4 {
            // The grid is coarser than this check: allow what can happen between its points.
            assert!(
                q[j] > lo[j] + 0.05 && q[j] < hi[j] - 0.05,
                "q{j} = {}",
                q[j]
            );
            assert!(qd[j].abs() < 1.6 && qdd[j].abs() < 4.3);
        }
    }
    // A naive excitation: one slow sine per joint, as large as the same limits allow.
    let mut naive = Fourier {
        period_s: 8.0,
        q0: center.to_vec(),
        a: vec![vec![0.0; 2]; 4],
        b: vec![vec![0.0; 2]; 4],
    };
    for j in 0..4 {
        naive.a[j] = vec![0.3, -0.3];
    }
    let c_naive = trajectory_condition(&naive, &r, &base, 60).unwrap();
    assert!(
        ex.condition < c_naive,
        "optimised {} vs naive {c_naive}",
        ex.condition
    );
    assert!(
        (trajectory_condition(f, &r, &base, 60).unwrap() - ex.condition).abs()
            < 1e-6 * ex.condition
    );
}
