//! Health checks on the measured state: error flags and temperature per motor, agreement of the
//! two motors of a drive, and the drives' joint-space state.

use super::{DriverError, FaultReason, ModuleDriver, MotorState};
use crate::transport::Transport;

/// How far above a position command's torque limit the measured torque may go (current
/// ripple, 0.01 A resolution) before it counts.
pub const TORQUE_LIMIT_MARGIN: f64 = 0.1;
/// Replies in a row above the limit that fault the module (a spike is not a collision).
pub const TORQUE_LIMIT_REPLIES: u32 = 3;

/// Cycles a drive's pair may go without a common one before each motor's newest is reported.
const PAIR_STALE_CYCLES: u64 = 10;

impl<T: Transport> ModuleDriver<T> {
    /// Health checks after a reply; the first problem found.
    pub(super) fn check_motor(&self, i: usize) -> Option<FaultReason> {
        let s = &self.state.motors[i];
        if !s.errors.is_empty() {
            return Some(FaultReason::MotorError {
                motor: s.label,
                flags: s.errors,
            });
        }
        if s.temperature_c > self.cfg.max_temperature_c {
            return Some(FaultReason::OverTemperature {
                motor: s.label,
                temperature_c: s.temperature_c,
                limit_c: self.cfg.max_temperature_c,
            });
        }
        None
    }

    /// A position-controlled motor whose measured torque stayed above its command's limit (by
    /// more than [`TORQUE_LIMIT_MARGIN`]) for [`TORQUE_LIMIT_REPLIES`] replies in a row: 0xA4
    /// cannot carry the limit, so the driver enforces it by faulting (the fault action holds
    /// the motor where it is, which takes the load off).
    pub(super) fn check_torque(&mut self, i: usize) -> Option<FaultReason> {
        let lim = self.motors[i].torque_limit_nm;
        let t = self.state.motors[i].torque_nm;
        if lim <= 0.0 || t.abs() <= lim * (1.0 + TORQUE_LIMIT_MARGIN) {
            self.motors[i].over_torque = 0;
            return None;
        }
        self.motors[i].over_torque += 1;
        (self.motors[i].over_torque >= TORQUE_LIMIT_REPLIES).then(|| FaultReason::TorqueLimit {
            motor: self.state.motors[i].label,
            torque_nm: t,
            limit_nm: lim,
        })
    }

    /// The pair disagreement of drive `d`, when both its motors have a position from the same
    /// cycle.
    pub(super) fn check_pair(&mut self, d: usize) -> Option<FaultReason> {
        let idx: Vec<usize> = (0..self.motors.len())
            .filter(|&i| self.motors[i].drive == d)
            .collect();
        let [a, b] = idx[..] else {
            return None;
        };
        let (sa, sb) = (&self.state.motors[a], &self.state.motors[b]);
        if sa.position_cycle.is_none() || sa.position_cycle != sb.position_cycle {
            return None;
        }
        let g = self.cfg.drives[d].gear_ratio;
        let joint = [sa.position_rad / g, sb.position_rad / g];
        let diff = (joint[0] - joint[1]).abs();
        self.state.drives[d].disagreement_rad = diff;
        (diff > self.cfg.pair_tolerance_rad).then(|| FaultReason::PairDisagreement {
            drive: self.cfg.drives[d].kind,
            motors: [sa.label, sb.label],
            joint_rad: joint,
            tolerance_rad: self.cfg.pair_tolerance_rad,
        })
    }

    pub(super) fn check_pairs_now(&mut self, during: &'static str) -> Result<(), DriverError> {
        for d in 0..self.cfg.drives.len() {
            if let Some(r) = self.check_pair(d) {
                return Err(DriverError::Refused {
                    during,
                    reason: r.to_string(),
                });
            }
        }
        Ok(())
    }

    pub(super) fn check_health_now(&self, during: &'static str) -> Result<(), DriverError> {
        for i in 0..self.motors.len() {
            if let Some(r) = self.check_motor(i) {
                return Err(DriverError::Refused {
                    during,
                    reason: r.to_string(),
                });
            }
        }
        Ok(())
    }

    /// Reports the two motors of each drive from their newest common cycle (see
    /// [`MotorState::paired_position_rad`]), and the drives' joint values from them.
    pub(super) fn update_drives(&mut self) {
        for (d, dc) in self.cfg.drives.iter().enumerate() {
            let idx: Vec<usize> = (0..self.motors.len())
                .filter(|&i| self.motors[i].drive == d)
                .collect();
            let n = idx.len().max(1) as f64;
            let motors = &mut self.state.motors;
            let same_cycle = idx
                .windows(2)
                .all(|w| motors[w[0]].position_cycle == motors[w[1]].position_cycle);
            // Without a common cycle for PAIR_STALE_CYCLES (a reply that always comes a cycle
            // late), each motor's newest is reported rather than a frozen snapshot.
            let newest = idx.iter().filter_map(|&i| motors[i].position_cycle).min();
            for &i in &idx {
                let s = &mut motors[i];
                let stale = match (s.paired_cycle, newest) {
                    (Some(p), Some(n)) => n >= p + PAIR_STALE_CYCLES,
                    _ => true,
                };
                if same_cycle || stale {
                    s.paired_position_rad = Some(s.position_rad);
                    s.paired_cycle = s.position_cycle;
                }
            }
            let sum = |f: fn(&MotorState) -> f64| idx.iter().map(|&i| f(&motors[i])).sum::<f64>();
            let position = sum(|s| s.paired_position_rad.unwrap_or(s.position_rad));
            let velocity = sum(|s| s.velocity_rad_s);
            let torque = sum(|s| s.torque_nm);
            let ds = &mut self.state.drives[d];
            ds.position_rad = position / n / dc.gear_ratio;
            ds.velocity_rad_s = velocity / n / dc.gear_ratio;
            ds.torque_nm = torque * dc.gear_ratio;
        }
    }
}
