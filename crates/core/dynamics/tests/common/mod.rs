//! Shared helpers of the dynamics tests: arms, modes, reproducible random states.
#![allow(dead_code)]

use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, HostArm, ModeString, Size, UnitSpec};

pub fn modes(s: &str) -> ModeString {
    s.parse().unwrap()
}

/// An arm of `n` units cycling large, medium, small, with a payload and a tool.
pub fn arm(n: usize, payload: f64) -> ArmSpec {
    let sizes = [Size::Large, Size::Medium, Size::Small];
    let units = (0..n).map(|i| UnitSpec::from_size(sizes[i % 3])).collect();
    let mut spec = ArmSpec::from_units("test", units);
    spec.payload = payload;
    spec.tool_offset = 0.03;
    spec
}

/// The UR5 with `n` small units on its flange.
pub fn ur5_arm(n: usize, payload: f64) -> ArmSpec {
    let units = (0..n).map(|_| UnitSpec::from_size(Size::Small)).collect();
    let mut spec = ArmSpec::from_units("ur5_wrist", units);
    spec.host = Some(HostArm::ur5());
    spec.q0 = vec![0.0; spec.dof()];
    spec.payload = payload;
    spec.tool_offset = 0.02;
    spec
}

/// Uniform in [lo, hi).
pub fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

/// A random state inside the joint ranges (P units' θ inside [0.05, π − 0.05]).
pub fn random_state(
    spec: &ArmSpec,
    m: &ModeString,
    rng: &mut SplitMix64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (lo, hi) = spec.joint_ranges(m);
    let q: Vec<f64> = lo
        .iter()
        .zip(&hi)
        .map(|(a, b)| {
            let (a, b) = (a.max(-3.0), b.min(3.0));
            uniform(rng, a + 0.05, b - 0.05)
        })
        .collect();
    let qd = (0..q.len()).map(|_| uniform(rng, -2.0, 2.0)).collect();
    let qdd = (0..q.len()).map(|_| uniform(rng, -3.0, 3.0)).collect();
    (q, qd, qdd)
}

/// Every mode string of 1..=n units.
pub fn all_modes(n: usize) -> Vec<ModeString> {
    (1..=n).flat_map(ModeString::enumerate).collect()
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Arms to check: 1–3 units in every mode string, and the UR5 with one and two small units.
pub fn cases() -> Vec<(ArmSpec, ModeString)> {
    let mut out = Vec::new();
    for m in all_modes(3) {
        out.push((arm(m.len(), 1.5), m));
    }
    for m in all_modes(2) {
        out.push((ur5_arm(m.len(), 0.3), m));
    }
    out
}
