//! Quintic polynomial segments: position, velocity and acceleration given at both ends.

/// One joint's quintic `q(t) = Σ cₖ tᵏ` on `[0, T]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    c: [f64; 6],
}

impl Quintic {
    /// The quintic through `(q0, v0, a0)` at 0 and `(q1, v1, a1)` at `t`.
    pub fn new(q0: f64, v0: f64, a0: f64, q1: f64, v1: f64, a1: f64, t: f64) -> Self {
        if t <= 0.0 {
            return Quintic {
                c: [q1, 0.0, 0.0, 0.0, 0.0, 0.0],
            };
        }
        let (t2, t3) = (t * t, t * t * t);
        let (t4, t5) = (t3 * t, t3 * t2);
        let h = q1 - q0;
        Quintic {
            c: [
                q0,
                v0,
                0.5 * a0,
                (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3),
                (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2) / (2.0 * t4),
                (12.0 * h - 6.0 * (v1 + v0) * t - (a0 - a1) * t2) / (2.0 * t5),
            ],
        }
    }

    /// Position, velocity, acceleration at `t`.
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let c = &self.c;
        let q = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let v = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let a = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        (q, v, a)
    }
}

/// Peak |velocity| of a rest-to-rest quintic over distance `d` in time `t`: 15/8 · d/t.
pub const REST_TO_REST_PEAK_VELOCITY: f64 = 1.875;
/// Peak |acceleration| of a rest-to-rest quintic: 10/√3 · d/t².
pub const REST_TO_REST_PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;

/// Shortest duration of a rest-to-rest quintic over `d` within `vmax` and `amax`.
pub fn rest_to_rest_duration(d: f64, vmax: f64, amax: f64) -> f64 {
    let d = d.abs();
    (REST_TO_REST_PEAK_VELOCITY * d / vmax).max((REST_TO_REST_PEAK_ACCELERATION * d / amax).sqrt())
}

/// One quintic per joint between two boundary states (q, q̇, q̈) over one duration: how every
/// trajectory segment is evaluated, by the planner and wherever a segment travels as a message
/// (the executor, the logger's path preview).
#[derive(Debug, Clone, PartialEq)]
pub struct JointQuintics {
    polys: Vec<Quintic>,
    duration: f64,
}

impl JointQuintics {
    /// Through `start = [q, q̇, q̈]` at 0 and `end = [q, q̇, q̈]` at `duration` `[s]`; the joint
    /// count is the shortest slice's.
    pub fn new(start: [&[f64]; 3], end: [&[f64]; 3], duration: f64) -> Self {
        let n = start.iter().chain(&end).map(|s| s.len()).min().unwrap_or(0);
        let polys = (0..n)
            .map(|j| {
                Quintic::new(
                    start[0][j],
                    start[1][j],
                    start[2][j],
                    end[0][j],
                    end[1][j],
                    end[2][j],
                    duration,
                )
            })
            .collect();
        Self { polys, duration }
    }

    /// From rest at `q_start` to rest at `q_end`.
    pub fn rest_to_rest(q_start: &[f64], q_end: &[f64], duration: f64) -> Self {
        let zero = vec![0.0; q_start.len().min(q_end.len())];
        Self::new([q_start, &zero, &zero], [q_end, &zero, &zero], duration)
    }

    /// Duration `[s]`.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Position, velocity and acceleration at `t`, clamped to [0, duration].
    pub fn eval(&self, t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let t = t.clamp(0.0, self.duration.max(0.0));
        let n = self.polys.len();
        let (mut q, mut qd, mut qdd) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for p in &self.polys {
            let (a, b, c) = p.eval(t);
            q.push(a);
            qd.push(b);
            qdd.push(c);
        }
        (q, qd, qdd)
    }
}

/// The normalised time τ ∈ [0, 1] at which a rest-to-rest quintic has covered the fraction `s`
/// of its way (`10τ³ − 15τ⁴ + 6τ⁵ = s`, monotone, solved by bisection to 1e-12).
pub fn time_of_progress(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    if s == 0.0 || s == 1.0 {
        return s;
    }
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..50 {
        let m = 0.5 * (lo + hi);
        let p = m * m * m * (10.0 + m * (-15.0 + 6.0 * m));
        if p < s {
            lo = m;
        } else {
            hi = m;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meets_boundary_conditions() {
        let p = Quintic::new(0.3, -0.2, 0.5, 1.7, 0.4, -1.0, 2.5);
        let (q0, v0, a0) = p.eval(0.0);
        let (q1, v1, a1) = p.eval(2.5);
        for (a, b) in [
            (q0, 0.3),
            (v0, -0.2),
            (a0, 0.5),
            (q1, 1.7),
            (v1, 0.4),
            (a1, -1.0),
        ] {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn rest_to_rest_peaks_match_the_closed_form() {
        let (d, t) = (1.3, 2.0);
        let p = Quintic::new(0.0, 0.0, 0.0, d, 0.0, 0.0, t);
        let (mut vmax, mut amax) = (0.0_f64, 0.0_f64);
        for k in 0..=20000 {
            let (_, v, a) = p.eval(t * f64::from(k) / 20000.0);
            vmax = vmax.max(v.abs());
            amax = amax.max(a.abs());
        }
        assert!((vmax - REST_TO_REST_PEAK_VELOCITY * d / t).abs() < 1e-6);
        assert!((amax - REST_TO_REST_PEAK_ACCELERATION * d / (t * t)).abs() < 1e-5);
    }

    #[test]
    fn joint_quintics_meet_both_boundary_states_and_clamp() {
        let m = JointQuintics::new(
            [&[0.1, -0.2], &[0.5, 0.0], &[0.0, 1.0]],
            [&[1.0, 0.3], &[0.0, -0.4], &[0.2, 0.0]],
            2.0,
        );
        let (q0, qd0, qdd0) = m.eval(0.0);
        let (q1, qd1, qdd1) = m.eval(2.0);
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(&q0, &[0.1, -0.2]) && close(&qd0, &[0.5, 0.0]) && close(&qdd0, &[0.0, 1.0]));
        assert!(close(&q1, &[1.0, 0.3]) && close(&qd1, &[0.0, -0.4]) && close(&qdd1, &[0.2, 0.0]));
        assert_eq!(m.eval(5.0), m.eval(2.0));
        assert_eq!(m.eval(-1.0), m.eval(0.0));
    }

    #[test]
    fn time_of_progress_inverts_the_rest_to_rest_profile() {
        for k in 0..=20 {
            let tau = k as f64 / 20.0;
            let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
            assert!((super::time_of_progress(s) - tau).abs() < 1e-9, "{tau}");
        }
    }
}
