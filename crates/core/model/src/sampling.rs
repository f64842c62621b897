//! Reproducible joint-space sampling (SplitMix64), identical across runs and languages.

/// SplitMix64: `state_k = seed + k·0x9E3779B97F4A7C15`, standard output mix.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose first output uses `state_1 = seed + golden`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// Output `k` (1-based) of the stream seeded with `seed`, without drawing the ones before
    /// (`state_k = seed + k·golden`): sample-major draws can then be split across threads.
    pub fn output_at(seed: u64, k: u64) -> u64 {
        SplitMix64::new(seed.wrapping_add(k.wrapping_sub(1).wrapping_mul(0x9E37_79B9_7F4A_7C15)))
            .next_u64()
    }

    /// Uniform `k` (1-based) in [0, 1), the same as the `k`-th [`SplitMix64::next_f64`].
    pub fn uniform_at(seed: u64, k: u64) -> f64 {
        (Self::output_at(seed, k) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Next 64-bit output.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1): `(x >> 11)·2⁻⁵³`.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1); the same as [`SplitMix64::next_f64`].
    pub fn uniform(&mut self) -> f64 {
        self.next_f64()
    }

    /// Standard normal from two uniforms (Box–Muller, cosine branch).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = self.next_f64().max(1e-300);
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// `count` joint vectors, sample-major: `q[s][j] = lo_j + (hi_j − lo_j)·u[s·n + j]`.
pub fn sample_configurations(lo: &[f64], hi: &[f64], count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|_| {
            lo.iter()
                .zip(hi)
                .map(|(a, b)| a + (b - a) * rng.next_f64())
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_reference_splitmix64() {
        // Reference outputs of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(r.next_u64(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn random_access_matches_the_stream() {
        for seed in [0, 20240607, u64::MAX] {
            let mut r = SplitMix64::new(seed);
            for k in 1..=1000 {
                let x = r.next_u64();
                assert_eq!(SplitMix64::output_at(seed, k), x, "seed {seed}, k {k}");
            }
            let mut r = SplitMix64::new(seed);
            assert_eq!(SplitMix64::uniform_at(seed, 1), r.next_f64());
        }
    }

    #[test]
    fn samples_stay_in_range_and_repeat() {
        let a = sample_configurations(&[-1.0, 0.0], &[1.0, 3.0], 100, 42);
        let b = sample_configurations(&[-1.0, 0.0], &[1.0, 3.0], 100, 42);
        assert_eq!(a, b);
        assert!(a
            .iter()
            .all(|q| (-1.0..1.0).contains(&q[0]) && (0.0..3.0).contains(&q[1])));
    }
}
