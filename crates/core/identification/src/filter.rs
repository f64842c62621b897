//! Zero-phase low-pass filtering and differentiation of sampled joint signals.

use crate::IdentError;

/// Second-order Butterworth low-pass (bilinear transform with a prewarped cutoff), run forward
/// and backward by [`Butterworth::filtfilt`] for zero phase: the filtered velocity and
/// acceleration stay aligned with the torque they are compared with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Butterworth {
    b: [f64; 3],
    a: [f64; 2],
}

impl Butterworth {
    /// A filter of `cutoff_hz` for samples at `sample_hz`.
    pub fn new(cutoff_hz: f64, sample_hz: f64) -> Result<Self, IdentError> {
        let nyquist_hz = 0.5 * sample_hz;
        if !(cutoff_hz > 0.0 && cutoff_hz < nyquist_hz) {
            return Err(IdentError::Cutoff {
                cutoff_hz,
                nyquist_hz,
            });
        }
        let k = (std::f64::consts::PI * cutoff_hz / sample_hz).tan();
        let r2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + r2 * k + k * k);
        let b0 = k * k * norm;
        Ok(Butterworth {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - r2 * k + k * k) * norm],
        })
    }

    /// One causal pass, started in the steady state of the first sample (no start transient).
    fn pass(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let ([b0, b1, b2], [a1, a2]) = (self.b, self.a);
        let mut z2 = (b2 - a2) * x0;
        let mut z1 = (1.0 - b0) * x0;
        for v in x.iter_mut() {
            let xin = *v;
            let y = b0 * xin + z1;
            z1 = b1 * xin - a1 * y + z2;
            z2 = b2 * xin - a2 * y;
            *v = y;
        }
    }

    /// Zero-phase filtering: forward, then backward, over the signal padded at both ends by
    /// its odd reflection (so the ends are not pulled towards zero).
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 3 {
            return x.to_vec();
        }
        let pad = (n - 1).min(64);
        let mut y = Vec::with_capacity(n + 2 * pad);
        y.extend((1..=pad).rev().map(|k| 2.0 * x[0] - x[k]));
        y.extend_from_slice(x);
        y.extend((1..=pad).map(|k| 2.0 * x[n - 1] - x[n - 1 - k]));
        self.pass(&mut y);
        y.reverse();
        self.pass(&mut y);
        y.reverse();
        y[pad..pad + n].to_vec()
    }
}

/// dx/dt by central differences over the sample times (one-sided at the ends).
pub fn derivative(t: &[f64], x: &[f64]) -> Vec<f64> {
    let n = x.len().min(t.len());
    if n < 2 {
        return vec![0.0; n];
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            (x[b] - x[a]) / (t[b] - t[a])
        })
        .collect()
}
