//! `pbt-ident-bench`: stacks the base regressor of the two-unit arm (BB, or `--modes`) over
//! `--seconds` of a 1 kHz excitation and solves the least squares with faer's column-pivoted QR
//! (what `pbt identify` uses) and SVD, and with nalgebra's QR and SVD on the same matrix, in
//! one run: times, ratios to faer's QR, and the solutions' agreement.

use anyhow::Result;
use clap::Parser;
use faer::prelude::*;
use pbt_dynamics::{Dynamics, Regressor};
use pbt_identification::{stack, BaseParameters, Fourier, Options, Prepared};
use pbt_model::{ArmSpec, ModeString};
use std::time::Instant;

#[derive(Parser)]
#[command(about = "Identification cost: regressor stacking, faer vs nalgebra least squares")]
struct Args {
    /// Recorded time [s] at 1 kHz.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Mode string of the two-unit arm.
    #[arg(long, default_value = "BB")]
    modes: String,
    /// Repetitions of each solve (the best is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
}

fn best<T>(repeat: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut out = None;
    let mut t = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let start = Instant::now();
        let v = f();
        t = t.min(start.elapsed().as_secs_f64());
        out = Some(v);
    }
    (t, out.expect("ran once"))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let spec = ArmSpec::demo_two_units();
    let modes: ModeString = args.modes.parse()?;
    let d = Dynamics::new(&spec, &modes)?;
    let r = Regressor::new(&d);
    let rows: Vec<usize> = (0..spec.dof()).collect();
    let base = BaseParameters::find(&r, &spec, &modes, &rows, 200, 7)?;
    // A 4-harmonic excitation around the middle of the ranges, its exact torques.
    let n = spec.dof();
    let mut f = Fourier {
        period_s: 10.0,
        q0: vec![
            0.0,
            if modes.modes()[0] == pbt_model::Mode::Bending {
                0.0
            } else {
                1.5
            },
            0.0,
            0.6,
        ],
        a: vec![vec![0.0; 4]; n],
        b: vec![vec![0.0; 4]; n],
    };
    for j in 0..n {
        for l in 1..4 {
            f.a[j][l] = 0.1 * ((3 * j + l) as f64).sin();
            f.b[j][l] = 0.1 * ((5 * j + l) as f64).cos();
        }
        f.a[j][0] = -f.a[j][1..].iter().sum::<f64>();
        f.b[j][0] = -(1..4).map(|l| (l + 1) as f64 * f.b[j][l]).sum::<f64>();
    }
    let count = (args.seconds * 1000.0) as usize;
    let mut data = Prepared {
        t: vec![],
        q: vec![],
        qd: vec![],
        qdd: vec![],
        tau: vec![],
    };
    let pi = r.parameters().to_vec();
    let mut y = vec![0.0; n * r.len()];
    for i in 0..count {
        let t = i as f64 * 1e-3;
        let (q, qd, qdd) = f.eval(t);
        r.compute_into(&q, &qd, &qdd, &mut y)?;
        let tau = (0..n)
            .map(|j| (0..r.len()).map(|c| y[j * r.len() + c] * pi[c]).sum())
            .collect();
        data.t.push(t);
        data.q.push(q);
        data.qd.push(qd);
        data.qdd.push(qdd);
        data.tau.push(tau);
    }
    let options = Options {
        trim: 0,
        ..Options::default()
    };
    let (t_stack, s) = best(args.repeat, || stack(&r, &base, &data, &options));
    let s = s?;
    let (m, c) = (s.a.nrows(), s.a.ncols());
    println!(
        "{} s at 1 kHz of {modes}: {m} rows × {c} base parameters ({} in π); stacking {:.1} ms ({:.2} µs per sample)",
        args.seconds,
        r.len(),
        t_stack * 1e3,
        t_stack * 1e6 / count as f64
    );
    let b = Mat::from_fn(m, 1, |i, _| s.b[i]);
    let (t_fqr, x_fqr) = best(args.repeat, || s.a.col_piv_qr().solve_lstsq(&b));
    let (t_fsvd, x_fsvd) = best(args.repeat, || {
        s.a.thin_svd().map(|svd| svd.pseudoinverse() * &b)
    });
    let x_fsvd = x_fsvd.map_err(|e| anyhow::anyhow!("faer svd: {e:?}"))?;
    let an = nalgebra::DMatrix::from_fn(m, c, |i, j| s.a[(i, j)]);
    let bn = nalgebra::DVector::from_column_slice(&s.b);
    let (t_nqr, x_nqr) = best(args.repeat, || {
        let qr = an.clone().qr();
        let qtb = qr.q().transpose() * &bn;
        qr.r().solve_upper_triangular(&qtb)
    });
    let (t_nsvd, x_nsvd) = best(args.repeat, || an.clone().svd(true, true).solve(&bn, 1e-12));
    let x_nqr = x_nqr.ok_or_else(|| anyhow::anyhow!("nalgebra qr: singular R"))?;
    let x_nsvd = x_nsvd.map_err(|e| anyhow::anyhow!("nalgebra svd: {e}"))?;
    let truth = base.beta(&pi);
    let err = |x: &dyn Fn(usize) -> f64| -> f64 {
        (0..c)
            .map(|i| ((x(i) - truth[i]) / truth[i].abs().max(1e-9)).abs())
            .fold(0.0, f64::max)
    };
    println!(
        "{:<34} {:>10} {:>10} {:>16}",
        "solve", "time", "× faer QR", "max rel. error"
    );
    for (name, t, e) in [
        ("faer column-pivoted QR", t_fqr, err(&|i| x_fqr[(i, 0)])),
        (
            "faer thin SVD (pseudoinverse)",
            t_fsvd,
            err(&|i| x_fsvd[(i, 0)]),
        ),
        ("nalgebra QR (Householder)", t_nqr, err(&|i| x_nqr[i])),
        ("nalgebra SVD", t_nsvd, err(&|i| x_nsvd[i])),
    ] {
        println!(
            "{name:<34} {:>8.1} ms {:>10.2} {:>16.2e}",
            t * 1e3,
            t / t_fqr,
            e
        );
    }
    println!(
        "stack + faer QR: {:.1} ms (goal ≤ 1 s for the two-unit arm)",
        (t_stack + t_fqr) * 1e3
    );
    Ok(())
}
