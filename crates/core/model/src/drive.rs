//! How a unit's motors move its joints (conventions "Motor mapping"), and the tolerances every
//! layer checks them with. The dynamics, the driver host, the simulator and the CAN driver all
//! read these: none of them writes a ratio or a tolerance of its own.

use crate::mode::Mode;

/// Most motors one module has (base, linear drive, bending drive: 1 + 2 + 2, with one spare).
pub const MAX_MOTORS: usize = 6;

/// |θ| below which a unit counts as fully stretched: the clutch may engage (P → B) or release
/// (B → P) only there `[rad]`.
pub const CLUTCH_TOLERANCE_RAD: f64 = 0.01;

/// Largest disagreement between two motors of one drive, as joint angle, before the module
/// faults `[rad]`.
pub const PAIR_TOLERANCE_RAD: f64 = 0.02;

/// The reductions between a unit's θ and its two drives.
///
/// In P (clutch released) the linear drive moves θ with `α = r_lin θ/2`; in B (clutch engaged) the
/// bending drive with `α = r_rev θ`. The motors of a drive share its torque equally. φ is driven
/// by the base motor directly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transmission {
    /// Linear-drive reduction r_lin.
    pub r_lin: f64,
    /// Bending-drive reduction r_rev.
    pub r_rev: f64,
}

impl Transmission {
    /// Motor angle per joint angle of the base motor (it drives φ directly).
    pub const PHI_RATIO: f64 = 1.0;

    /// Motor angle per joint angle, α/θ, of the drive that moves θ in `mode`: `r_lin/2` in P,
    /// `r_rev` in B.
    pub fn theta_ratio(&self, mode: Mode) -> f64 {
        match mode {
            Mode::Prismatic => self.r_lin / 2.0,
            Mode::Bending => self.r_rev,
        }
    }

    /// Output torque of each of the `motors` motors of the θ drive in `mode` for a joint torque
    /// `tau_theta` (shared equally): `τ_θ / (ratio · n)`.
    pub fn motor_torque(&self, mode: Mode, tau_theta: f64, motors: usize) -> f64 {
        tau_theta / (self.theta_ratio(mode) * motors.max(1) as f64)
    }

    /// Joint torque of the θ drive in `mode` whose motors give `motor_torque_sum` together:
    /// `ratio · Σ τ_m`.
    pub fn joint_torque(&self, mode: Mode, motor_torque_sum: f64) -> f64 {
        self.theta_ratio(mode) * motor_torque_sum
    }
}

/// Fault bits of a module's state and of each motor, from the plugin's feedback to the
/// `ModuleState` message: one set for every layer.
pub mod fault {
    /// A motor or driver is over temperature.
    pub const OVER_TEMPERATURE: u32 = 1 << 0;
    /// Current above the motor's limit.
    pub const OVER_CURRENT: u32 = 1 << 1;
    /// The motor bus did not answer in time.
    pub const COMM_TIMEOUT: u32 = 1 << 2;
    /// Encoder error or lost multi-turn position (home again).
    pub const ENCODER: u32 = 1 << 3;
    /// A joint limit was reached.
    pub const JOINT_LIMIT: u32 = 1 << 4;
    /// The clutch did not reach the requested state.
    pub const CLUTCH: u32 = 1 << 5;
    /// The emergency stop is active.
    pub const ESTOP: u32 = 1 << 6;
    /// A command arrived after its deadline and was not applied.
    pub const COMMAND_LATE: u32 = 1 << 7;
    /// A gap in the command sequence was seen.
    pub const COMMAND_GAP: u32 = 1 << 8;
    /// The driver plugin reported an error (see the fault text).
    pub const DRIVER: u32 = 1 << 9;
    /// Two motors of one drive disagree by more than the pair tolerance.
    pub const PAIR_MISMATCH: u32 = 1 << 10;
    /// A command was not followed: from a second source, stale, backward or stamped ahead.
    pub const COMMAND_DROPPED: u32 = 1 << 11;
    /// The simulated world stopped the arm: a piece touched an obstacle or another piece.
    pub const CONTACT: u32 = 1 << 12;

    /// Every bit with its lower-case name, in bit order.
    pub const NAMES: [(u32, &str); 13] = [
        (OVER_TEMPERATURE, "over_temperature"),
        (OVER_CURRENT, "over_current"),
        (COMM_TIMEOUT, "comm_timeout"),
        (ENCODER, "encoder"),
        (JOINT_LIMIT, "joint_limit"),
        (CLUTCH, "clutch"),
        (ESTOP, "estop"),
        (COMMAND_LATE, "command_late"),
        (COMMAND_GAP, "command_gap"),
        (DRIVER, "driver"),
        (PAIR_MISMATCH, "pair_mismatch"),
        (COMMAND_DROPPED, "command_dropped"),
        (CONTACT, "contact"),
    ];
}

/// Wraps an angle to [−π, π) `[rad]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w >= PI {
        w - 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_follow_the_conventions_motor_mapping() {
        // Large unit: r_lin = 3, r_rev = 2. P: α = r_lin θ/2 → 1.5; B: α = r_rev θ → 2.
        let t = Transmission {
            r_lin: 3.0,
            r_rev: 2.0,
        };
        assert_eq!(t.theta_ratio(Mode::Prismatic), 1.5);
        assert_eq!(t.theta_ratio(Mode::Bending), 2.0);
        // 6 N·m at θ over a pair in P: 6 / (1.5 · 2) = 2 N·m each, and back.
        assert_eq!(t.motor_torque(Mode::Prismatic, 6.0, 2), 2.0);
        assert_eq!(t.joint_torque(Mode::Prismatic, 4.0), 6.0);
    }

    #[test]
    fn fault_bits_are_distinct_single_bits() {
        let mut all = 0;
        for (bit, _) in fault::NAMES {
            assert_eq!(bit.count_ones(), 1);
            assert_eq!(all & bit, 0);
            all |= bit;
        }
    }

    #[test]
    fn wrap_angle_is_half_open() {
        use std::f64::consts::PI;
        assert_eq!(wrap_angle(PI), -PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap_angle(0.25), 0.25);
    }
}
