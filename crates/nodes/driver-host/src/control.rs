//! The module's control logic, free of IPC and plugins: motor feedback → joint state,
//! module command → limited motor commands, the mode-switch interlock, the watchdog and the
//! latched e-stop.

use std::time::Duration;

use pbt_model::Mode;
use pbt_msgs::{
    fault, mode_code, Clutch, Control, FixedStr, ModuleCommand, ModuleState, MotorState,
};
use pbt_plugin_sdk::{clutch_request, motor_mode, Commands, Feedback, MotorCommand};

use crate::params::ModuleParams;

/// Settings of the [`Controller`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// A command older than this (by its stamp) is stale: hold position. By default, 100 ms.
    pub watchdog: Duration,
    /// |θ| within which the clutch may switch `[rad]`. By default,
    /// [`pbt_model::CLUTCH_TOLERANCE_RAD`].
    pub clutch_tolerance_rad: f64,
    /// |θ̇| below which the scissor counts as at rest `[rad/s]`. By default, 0.05 rad/s.
    pub rest_rate_rad_s: f64,
    /// Largest disagreement of two motors of one drive `[rad]`. By default,
    /// [`pbt_model::PAIR_TOLERANCE_RAD`].
    pub pair_tolerance_rad: f64,
    /// Time the clutch may take to reach the requested state. By default, 1 s.
    pub clutch_timeout: Duration,
    /// Width of the soft-limit zone inside each joint limit `[rad]`: in velocity and torque
    /// control the allowed speed or torque toward a limit ramps from its maximum at the zone's
    /// edge to zero at the limit. By default, 0.1 rad.
    pub soft_zone_rad: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            watchdog: Duration::from_millis(100),
            clutch_tolerance_rad: pbt_model::CLUTCH_TOLERANCE_RAD,
            rest_rate_rad_s: 0.05,
            pair_tolerance_rad: pbt_model::PAIR_TOLERANCE_RAD,
            clutch_timeout: Duration::from_secs(1),
            soft_zone_rad: 0.1,
        }
    }
}

/// Why the module is holding instead of following a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldReason {
    /// No command yet (or none since an e-stop reset).
    NoCommand,
    /// The newest command is older than the watchdog age.
    Watchdog,
    /// The newest command's deadline has passed.
    Deadline,
    /// The e-stop is latched.
    EStop,
    /// A mode switch was refused by the interlock.
    Interlock,
    /// The command asks to hold.
    Commanded,
    /// The feedback was not finite or the motors of a drive disagreed: latched until a reset.
    Fault,
}

/// How far ahead of the local clock a command's stamp may be (the clock is system-wide, so only
/// rounding separates sender and receiver) `[ns]`.
pub const FUTURE_SKEW_NS: u64 = 1_000_000;

/// Why a command was not taken (see [`Controller::on_command`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Dropped {
    /// Its stamp lies ahead of the local clock.
    #[error("stamped {} ms in the future", ahead_ns / 1_000_000)]
    Future {
        /// How far ahead `[ns]`.
        ahead_ns: u64,
    },
    /// Its stamp is older than the command already taken.
    #[error("stamped {} µs before the command it would replace", behind_ns / 1_000)]
    Backward {
        /// How much older `[ns]`.
        behind_ns: u64,
    },
    /// It was already older than the watchdog age when it arrived.
    #[error("{} ms old on arrival (stale)", age_ns / 1_000_000)]
    Stale {
        /// Its age `[ns]`.
        age_ns: u64,
    },
}

/// Something that happened in a cycle, for events and logs.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// A mode switch finished.
    ModeSwitched(Mode),
    /// A mode switch was refused; the reason.
    Refused(String),
    /// The clutch did not reach the requested state in time.
    ClutchTimeout(Mode),
}

/// The control logic of one module.
#[derive(Debug, Clone)]
pub struct Controller {
    p: ModuleParams,
    cfg: ControllerConfig,
    mode: Mode,
    switching: Option<(Mode, u64)>,
    clutch_request: u32,
    command: Option<ModuleCommand>,
    /// Local monotonic time the newest command was taken `[ns]`: the watchdog's clock.
    received_ns: u64,
    refused_sequence: u64,
    hold: Option<(f64, f64)>,
    hold_reason: Option<HoldReason>,
    estop: bool,
    reset_ns: u64,
    flags: u32,
    text: String,
    state: ModuleState,
    theta_rate: f64,
    notices: Vec<Notice>,
    feed_forward: [f64; 2],
    /// The latched feedback fault (its fault bit and text), until [`Controller::reset`].
    feedback_fault: Option<(u32, String)>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

impl Controller {
    /// A controller for a module, holding until the first command.
    pub fn new(p: ModuleParams, cfg: ControllerConfig) -> Self {
        let state = ModuleState {
            module: p.module as u16,
            n_motors: p.n_motors() as u8,
            mode: mode_code(p.mode0),
            ..ModuleState::default()
        };
        Self {
            mode: p.mode0,
            p,
            cfg,
            switching: None,
            clutch_request: clutch_request::KEEP,
            command: None,
            received_ns: 0,
            refused_sequence: 0,
            hold: None,
            hold_reason: None,
            estop: false,
            reset_ns: 0,
            flags: 0,
            text: String::new(),
            state,
            theta_rate: 0.0,
            notices: Vec::new(),
            feed_forward: [0.0; 2],
            feedback_fault: None,
        }
    }

    /// The dynamics process's joint torques for this module `[N·m]` (gravity compensation and
    /// the trajectory's feed-forward), added to the command's own feed-forward while following;
    /// `None` when there is no fresh one.
    pub fn set_feed_forward(&mut self, tau: Option<[f64; 2]>) {
        self.feed_forward = tau
            .filter(|t| t.iter().all(|x| x.is_finite()))
            .unwrap_or([0.0; 2]);
    }

    /// The module's parameters.
    pub fn params(&self) -> &ModuleParams {
        &self.p
    }

    /// The established mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The last computed state.
    pub fn state(&self) -> &ModuleState {
        &self.state
    }

    /// Why the module holds, `None` while it follows a command.
    pub fn hold_reason(&self) -> Option<HoldReason> {
        self.hold_reason
    }

    /// True while the e-stop is latched.
    pub fn estopped(&self) -> bool {
        self.estop
    }

    /// Takes what happened since the last call.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    /// Latches the e-stop (hold where it is until [`Controller::reset`]).
    pub fn estop(&mut self) {
        if !self.estop {
            self.estop = true;
            self.hold = None;
        }
    }

    /// The latched feedback fault, if any (non-finite feedback, a drive's motors disagreeing).
    pub fn feedback_fault(&self) -> Option<&str> {
        self.feedback_fault.as_ref().map(|(_, t)| t.as_str())
    }

    /// Releases the e-stop and a latched feedback fault at `now_ns`; commands stamped before then
    /// are ignored. A fault whose cause persists latches again at the next update.
    pub fn reset(&mut self, now_ns: u64) {
        self.estop = false;
        self.feedback_fault = None;
        self.reset_ns = now_ns;
        self.command = None;
        self.hold = None;
    }

    /// Takes a new command received at `now_ns` (local time), or says why it is dropped: stamped
    /// in the future, older than the command it would replace, or older than the watchdog age
    /// on arrival. The watchdog then times the command from its receipt, not from its stamp.
    pub fn on_command(&mut self, cmd: &ModuleCommand, now_ns: u64) -> Result<(), Dropped> {
        let stamp = cmd.header.stamp_ns;
        if stamp > now_ns.saturating_add(FUTURE_SKEW_NS) {
            return Err(Dropped::Future {
                ahead_ns: stamp - now_ns,
            });
        }
        if let Some(prev) = &self.command {
            if stamp < prev.header.stamp_ns {
                return Err(Dropped::Backward {
                    behind_ns: prev.header.stamp_ns - stamp,
                });
            }
        }
        let age = now_ns.saturating_sub(stamp);
        if age > self.cfg.watchdog.as_nanos() as u64 {
            return Err(Dropped::Stale { age_ns: age });
        }
        self.command = Some(*cmd);
        self.received_ns = now_ns;
        Ok(())
    }

    /// Marks a gap in the command sequence (shown in the state's flags for one cycle).
    pub fn note_gap(&mut self) {
        self.flags |= fault::COMMAND_GAP;
    }

    /// Marks a command that was not followed (shown in the state's flags for one cycle).
    pub fn note_dropped(&mut self) {
        self.flags |= fault::COMMAND_DROPPED;
    }

    /// Sets (or clears, with `None`) a driver fault shown in the state for this cycle only
    /// (a plugin on probation that failed and was rolled back).
    pub fn set_driver_fault(&mut self, text: Option<&str>) {
        match text {
            Some(t) => {
                self.flags |= fault::DRIVER;
                self.text = t.to_string();
            }
            None => self.flags &= !fault::DRIVER,
        }
    }

    /// Latches a fault (its bit and reason): the module holds at its last position until
    /// [`Controller::reset`]. An earlier latched fault keeps its reason.
    pub fn latch_fault(&mut self, bit: u32, text: &str) {
        self.feedback_fault
            .get_or_insert_with(|| (bit, text.to_string()));
    }

    /// Motor feedback → joint state; call once per cycle after `read`.
    pub fn update(&mut self, fb: &Feedback, now_ns: u64) -> &ModuleState {
        let motors = fb.motors();
        let p = &self.p;
        let c = Clutch::from_code(fb.clutch as u8);
        let sensed = fb.clutch & pbt_plugin_sdk::clutch::SENSED != 0;
        if p.clutch_sensor && !sensed && matches!(c, Clutch::Engaged | Clutch::Released) {
            // The mode must not follow what the driver merely commanded.
            self.feedback_fault.get_or_insert_with(|| {
                (
                    fault::CLUTCH,
                    "the clutch has a sensor (clutch_sensor = true) but the driver reports an \
                     unsensed clutch state: holding until reset"
                        .to_string(),
                )
            });
        } else {
            match (c, self.switching) {
                (Clutch::Engaged, _) => self.mode = Mode::Bending,
                (Clutch::Released, _) => self.mode = Mode::Prismatic,
                _ => {}
            }
        }
        if let Some((target, started)) = self.switching {
            if self.mode == target {
                self.switching = None;
                self.clutch_request = clutch_request::KEEP;
                self.notices.push(Notice::ModeSwitched(target));
            } else if now_ns.saturating_sub(started) > self.cfg.clutch_timeout.as_nanos() as u64 {
                self.switching = None;
                self.clutch_request = clutch_request::KEEP;
                // Latched: a later command does not clear it, only a reset does.
                let why = format!(
                    "clutch did not reach {} within {:?}: holding until reset",
                    if target == Mode::Bending {
                        "engaged"
                    } else {
                        "released"
                    },
                    self.cfg.clutch_timeout
                );
                self.feedback_fault.get_or_insert((fault::CLUTCH, why));
                self.notices.push(Notice::ClutchTimeout(target));
            }
        }
        let pos = |i: usize| motors.get(i).map_or(0.0, |m| m.position_rad);
        let vel = |i: usize| motors.get(i).map_or(0.0, |m| m.velocity_rad_s);
        let (drive, k) = p.drive(self.mode);
        let theta = mean(drive.iter().map(|&i| pos(i))) / k;
        let theta_rate = mean(drive.iter().map(|&i| vel(i))) / k;
        let spread = drive
            .iter()
            .map(|&i| pos(i))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            });
        let mut flags = fb.fault_flags | self.flags;
        // φ stays continuous: the base motor's own angle, never wrapped (a hold at a wrapped
        // angle would turn the base a full revolution).
        let phi = pos(p.base);
        let phi_rate = vel(p.base);
        let drive_name = if self.mode == Mode::Bending {
            "bending"
        } else {
            "linear"
        };
        let finite = [phi, phi_rate, theta, theta_rate]
            .iter()
            .all(|x| x.is_finite());
        if !finite {
            self.feedback_fault.get_or_insert_with(|| {
                let why = format!(
                    "non-finite feedback (φ {phi}, φ̇ {phi_rate}, θ {theta}, θ̇ {theta_rate}): \
                     holding at the last finite position until reset"
                );
                (fault::ENCODER, why)
            });
        } else if drive.len() > 1 && spread.1 - spread.0 > self.cfg.pair_tolerance_rad {
            flags |= fault::PAIR_MISMATCH;
            self.feedback_fault.get_or_insert_with(|| {
                let why = format!(
                    "{drive_name} drive motors disagree by {:.4} rad (tolerance {} rad): \
                     holding until reset",
                    spread.1 - spread.0,
                    self.cfg.pair_tolerance_rad
                );
                (fault::PAIR_MISMATCH, why)
            });
        }
        if let Some((bit, _)) = &self.feedback_fault {
            flags |= bit;
        }
        let s = &mut self.state;
        s.header.stamp_ns = if fb.stamp_ns != 0 {
            fb.stamp_ns
        } else {
            now_ns
        };
        s.module = p.module as u16;
        s.n_motors = motors.len() as u8;
        s.mode = mode_code(self.mode);
        s.clutch = c as u8;
        // Non-finite feedback keeps the last finite joint state (the hold point).
        if finite {
            s.phi_rad = phi;
            s.phi_rate_rad_s = phi_rate;
            s.theta_rad = theta;
            s.theta_rate_rad_s = theta_rate;
        } else {
            s.phi_rate_rad_s = 0.0;
            s.theta_rate_rad_s = 0.0;
        }
        for (o, m) in s.motors.iter_mut().zip(motors) {
            *o = MotorState {
                position_rad: m.position_rad,
                velocity_rad_s: m.velocity_rad_s,
                current_a: m.current_a,
                temperature_c: m.temperature_c,
                fault_flags: m.fault_flags,
                pad0: 0,
            };
            flags |= m.fault_flags;
        }
        if self.estop {
            flags |= fault::ESTOP;
        }
        // The most pressing reason, borrowed (no allocation in the 1 kHz loop).
        let text: &str = if self.estop {
            "e-stop latched: holding until reset"
        } else if let Some((_, why)) = &self.feedback_fault {
            why
        } else if !self.text.is_empty() {
            &self.text
        } else {
            fb.fault_text()
        };
        s.fault_flags = flags;
        s.fault_text = FixedStr::new(text);
        self.theta_rate = if finite { theta_rate } else { 0.0 };
        // A gap and a clamped setpoint are shown once.
        self.flags &= !(fault::COMMAND_GAP | fault::COMMAND_DROPPED | fault::JOINT_LIMIT);
        &self.state
    }

    fn refuse(&mut self, cmd: &ModuleCommand, why: String) {
        if self.refused_sequence != cmd.header.sequence {
            self.refused_sequence = cmd.header.sequence;
            self.notices.push(Notice::Refused(why.clone()));
        }
        self.flags |= fault::CLUTCH;
        self.text = why;
    }

    /// Checks a mode request against the interlock; true when it may go ahead.
    fn interlock(&mut self, cmd: &ModuleCommand, target: Mode, now_ns: u64) -> bool {
        if self.switching.is_some() {
            return true;
        }
        let theta = self.state.theta_rad;
        let tol = self.cfg.clutch_tolerance_rad;
        let (from, to) = (self.mode.letter(), target.letter());
        let why = if theta.abs() > tol {
            Some(format!(
                "{from}->{to} refused: theta {theta:.3} rad, must be within {tol} of 0"
            ))
        } else if target == Mode::Bending && self.theta_rate.abs() > self.cfg.rest_rate_rad_s {
            Some(format!(
                "{from}->{to} refused: scissor moving at {:.3} rad/s",
                self.theta_rate
            ))
        } else {
            None
        };
        match why {
            Some(w) => {
                self.refuse(cmd, w);
                false
            }
            None => {
                self.switching = Some((target, now_ns));
                self.clutch_request = if target == Mode::Bending {
                    clutch_request::ENGAGE
                } else {
                    clutch_request::RELEASE
                };
                if self.flags & fault::CLUTCH != 0 {
                    self.flags &= !fault::CLUTCH;
                    self.text.clear();
                }
                true
            }
        }
    }

    /// The motor commands for this cycle (after [`Controller::update`]).
    pub fn commands(&mut self, now_ns: u64) -> Commands {
        let reason = self.follow(now_ns);
        let (phi, theta, dphi, dtheta, tphi, ttheta, control) = match (reason, self.command) {
            (None, Some(c)) => (
                c.phi_rad,
                c.theta_rad,
                c.phi_rate_rad_s,
                c.theta_rate_rad_s,
                c.phi_torque_ff_nm + self.feed_forward[0],
                c.theta_torque_ff_nm + self.feed_forward[1],
                c.control(),
            ),
            _ => {
                let (hp, ht) = *self
                    .hold
                    .get_or_insert((self.state.phi_rad, self.state.theta_rad));
                (hp, ht, 0.0, 0.0, 0.0, 0.0, Control::Hold)
            }
        };
        if reason.is_none() {
            self.hold = None;
        }
        self.hold_reason = reason;
        self.motor_commands(control, [phi, theta], [dphi, dtheta], [tphi, ttheta])
    }

    /// Decides whether to follow the newest command; `Some(reason)` to hold instead.
    fn follow(&mut self, now_ns: u64) -> Option<HoldReason> {
        if self.estop {
            return Some(HoldReason::EStop);
        }
        if self.feedback_fault.is_some() {
            return Some(HoldReason::Fault);
        }
        let Some(cmd) = self.command else {
            return Some(HoldReason::NoCommand);
        };
        if cmd.header.stamp_ns < self.reset_ns {
            return Some(HoldReason::NoCommand);
        }
        let age = now_ns.saturating_sub(self.received_ns);
        if age > self.cfg.watchdog.as_nanos() as u64 {
            self.flags |= fault::COMMAND_LATE;
            self.text = format!(
                "watchdog: newest command is {} ms old, holding",
                age / 1_000_000
            );
            return Some(HoldReason::Watchdog);
        }
        if cmd.is_expired(now_ns) {
            self.flags |= fault::COMMAND_LATE;
            self.text = "command past its deadline, holding".to_string();
            return Some(HoldReason::Deadline);
        }
        if self.flags & fault::COMMAND_LATE != 0 {
            self.flags &= !fault::COMMAND_LATE;
            self.text.clear();
        }
        if let Some(target) = cmd.mode_request() {
            if target != self.mode && !self.interlock(&cmd, target, now_ns) {
                return Some(HoldReason::Interlock);
            }
        } else if self.flags & fault::CLUTCH != 0 && self.switching.is_none() {
            // A command without a (violating) mode request clears an earlier refusal.
            self.flags &= !fault::CLUTCH;
            self.text.clear();
        }
        if cmd.control() == Control::Hold {
            return Some(HoldReason::Commanded);
        }
        None
    }

    fn motor_commands(
        &mut self,
        control: Control,
        pos: [f64; 2],
        vel: [f64; 2],
        torque: [f64; 2],
    ) -> Commands {
        let p = &self.p;
        let mode = self.mode;
        let switching = self.switching.is_some();
        let (lo, hi) = p.theta_range(mode);
        let clamp = |x: f64, lo: f64, hi: f64, hit: &mut bool| {
            let x = if x.is_finite() { x } else { 0.0 };
            let y = x.clamp(lo, hi);
            *hit |= y != x;
            y
        };
        let mut hit = false;
        let phi = clamp(pos[0], p.phi_range.0, p.phi_range.1, &mut hit);
        // While the clutch switches, θ stays at 0 (both drives hold it).
        let theta = if switching {
            0.0
        } else {
            clamp(pos[1], lo, hi, &mut hit)
        };
        let dphi = clamp(vel[0], -p.phi_rate_max, p.phi_rate_max, &mut hit);
        let mut dtheta = clamp(vel[1], -p.theta_rate_max, p.theta_rate_max, &mut hit);
        let tphi = clamp(torque[0], -p.phi_torque_max, p.phi_torque_max, &mut hit);
        let tmax = p.theta_torque_max(mode);
        let ttheta = clamp(torque[1], -tmax, tmax, &mut hit);
        // Soft limits: velocity and torque control cannot drive a joint through its limits;
        // what they may apply toward a limit ramps to zero across the zone inside it.
        let zone = self.cfg.soft_zone_rad.max(1e-6);
        let soft = |v: f64, x: f64, lo: f64, hi: f64, max: f64, hit: &mut bool| {
            let room = if v > 0.0 { hi - x } else { x - lo };
            let allowed = max * (room / zone).clamp(0.0, 1.0);
            let y = v.clamp(-allowed, allowed);
            *hit |= y != v;
            y
        };
        let (x_phi, x_theta) = (self.state.phi_rad, self.state.theta_rad);
        let (plo, phi_hi) = p.phi_range;
        let (mut dphi, mut tphi, mut ttheta) = (dphi, tphi, ttheta);
        match control {
            Control::Velocity => {
                dphi = soft(dphi, x_phi, plo, phi_hi, p.phi_rate_max, &mut hit);
                dtheta = soft(dtheta, x_theta, lo, hi, p.theta_rate_max, &mut hit);
            }
            Control::Torque => {
                tphi = soft(tphi, x_phi, plo, phi_hi, p.phi_torque_max, &mut hit);
                ttheta = soft(ttheta, x_theta, lo, hi, tmax, &mut hit);
            }
            _ => {}
        }
        if hit {
            self.flags |= fault::JOINT_LIMIT;
        }
        let n = p.n_motors();
        let mut out = Commands {
            n_motors: n as u32,
            clutch: self.clutch_request,
            ..Commands::default()
        };
        let limit = |i: usize, rate: f64| MotorCommand {
            max_torque_nm: p.motor_peak_nm[i],
            max_velocity_rad_s: rate,
            ..MotorCommand::default()
        };
        let hold_at = |i: usize, a: f64, rate: f64| MotorCommand {
            mode: motor_mode::POSITION,
            position_rad: a,
            ..limit(i, rate)
        };
        let (drive, k) = p.drive(mode);
        let other = p.drive(mode.other());
        let theta_motor_rate = p.theta_rate_max * k;
        let motor = |m: u32, a: f64, da: f64, t: f64, i: usize, rate: f64| MotorCommand {
            mode: m,
            position_rad: a,
            velocity_rad_s: da,
            torque_nm: t,
            ..limit(i, rate)
        };
        match control {
            Control::Disable => {
                for m in out.motors.iter_mut().take(n) {
                    m.mode = motor_mode::OFF;
                }
            }
            _ => {
                let m = match control {
                    Control::Velocity => motor_mode::VELOCITY,
                    Control::Torque => motor_mode::TORQUE,
                    _ => motor_mode::POSITION,
                };
                let (dphi, dtheta, tphi, ttheta) = if control == Control::Hold {
                    (0.0, 0.0, 0.0, 0.0)
                } else {
                    (dphi, dtheta, tphi, ttheta)
                };
                out.motors[p.base] = motor(m, phi, dphi, tphi, p.base, p.phi_rate_max);
                let tm = p.transmission().motor_torque(mode, ttheta, drive.len());
                for &i in drive {
                    out.motors[i] = if switching {
                        hold_at(i, 0.0, theta_motor_rate)
                    } else {
                        motor(m, k * theta, k * dtheta, tm, i, theta_motor_rate)
                    };
                }
                // The other drive holds θ's zero: in B the linear drive keeps the scissor
                // stretched, in P the bending motors wait at the engage position.
                for &i in other.0 {
                    out.motors[i] = hold_at(i, 0.0, p.theta_rate_max * other.1);
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbt_model::ArmSpec;
    use pbt_msgs::{Header, MODE_REQUEST_BENDING};
    use pbt_plugin_sdk::{clutch, MotorFeedback};

    fn ctl() -> Controller {
        let p = ModuleParams::new(&ArmSpec::demo_two_units(), 1).unwrap();
        Controller::new(p, ControllerConfig::default())
    }

    fn fb(theta: f64, clutch_code: u32) -> Feedback {
        let mut f = Feedback {
            n_motors: 5,
            clutch: clutch_code,
            ..Feedback::default()
        };
        let a = [0.1, 1.5 * theta, 1.5 * theta, 0.0, 0.0];
        for (m, a) in f.motors.iter_mut().zip(a) {
            *m = MotorFeedback {
                position_rad: a,
                ..MotorFeedback::default()
            };
        }
        f
    }

    fn cmd(seq: u64, stamp: u64, theta: f64, mode_request: u8) -> ModuleCommand {
        ModuleCommand {
            header: Header {
                sequence: seq,
                stamp_ns: stamp,
            },
            control: Control::Position as u8,
            mode_request,
            theta_rad: theta,
            ..ModuleCommand::default()
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn joint_state_from_the_linear_drive() {
        let mut c = ctl();
        let s = c.update(&fb(0.8, clutch::RELEASED), 1);
        assert!((s.theta_rad - 0.8).abs() < 1e-12);
        assert!((s.phi_rad - 0.1).abs() < 1e-12);
        assert_eq!(s.clutch(), Clutch::Released);
    }

    #[test]
    fn follows_a_command_and_maps_it_to_motors() {
        let mut c = ctl();
        c.update(&fb(0.8, clutch::RELEASED), 1000 * MS);
        c.on_command(&cmd(1, 1000 * MS, 0.6, 0), 1000 * MS).unwrap();
        let m = c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), None);
        assert!((m.motors[1].position_rad - 0.9).abs() < 1e-12);
        assert_eq!(m.motors[1], m.motors[2], "pair in sync");
        assert_eq!(m.motors[3].position_rad, 0.0);
    }

    #[test]
    fn dynamics_feed_forward_is_added_while_following_only() {
        let mut c = ctl();
        c.update(&fb(0.8, clutch::RELEASED), 1000 * MS);
        c.on_command(&cmd(1, 1000 * MS, 0.6, 0), 1000 * MS).unwrap();
        c.set_feed_forward(Some([0.5, -6.0]));
        let m = c.commands(1001 * MS);
        // P mode, linear pair: τ_m = 2 τ_θ / r_lin / 2 motors = 2·(−6)/3/2 = −2 N·m each.
        assert!(
            (m.motors[1].torque_nm + 2.0).abs() < 1e-12,
            "{:?}",
            m.motors[1]
        );
        assert!((m.motors[0].torque_nm - 0.5).abs() < 1e-12);
        c.estop();
        let m = c.commands(1002 * MS);
        assert_eq!(m.motors[1].torque_nm, 0.0, "no feed-forward while holding");
    }

    #[test]
    fn limits_are_enforced() {
        let mut c = ctl();
        c.update(&fb(0.8, clutch::RELEASED), 1000 * MS);
        let mut k = cmd(1, 1000 * MS, -0.5, 0);
        k.theta_torque_ff_nm = 1e6;
        c.on_command(&k, 1000 * MS).unwrap();
        let m = c.commands(1001 * MS);
        assert_eq!(m.motors[1].position_rad, 0.0, "θ clamped to P's range");
        assert!((m.motors[1].torque_nm - 120.0 / 1.5 / 2.0).abs() < 1e-9);
        let s = c.update(&fb(0.8, clutch::RELEASED), 1002 * MS);
        assert_ne!(s.fault_flags & fault::JOINT_LIMIT, 0);
    }

    #[test]
    fn interlock_refuses_an_early_clutch_switch() {
        let mut c = ctl();
        c.update(&fb(0.5, clutch::RELEASED), 1000 * MS);
        c.on_command(&cmd(1, 1000 * MS, 0.0, MODE_REQUEST_BENDING), 1000 * MS)
            .unwrap();
        let m = c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Interlock));
        assert_eq!(m.clutch, clutch_request::KEEP);
        let s = c.update(&fb(0.5, clutch::RELEASED), 1002 * MS);
        assert_ne!(s.fault_flags & fault::CLUTCH, 0);
        assert!(
            s.fault_text.as_str().contains("refused"),
            "{}",
            s.fault_text
        );
        assert!(matches!(c.take_notices()[..], [Notice::Refused(_)]));
        // At θ = 0 it goes ahead, and the mode follows the clutch.
        c.update(&fb(0.0, clutch::RELEASED), 1003 * MS);
        c.on_command(&cmd(2, 1003 * MS, 0.0, MODE_REQUEST_BENDING), 1003 * MS)
            .unwrap();
        let m = c.commands(1004 * MS);
        assert_eq!(m.clutch, clutch_request::ENGAGE);
        c.update(&fb(0.0, clutch::ENGAGED), 1005 * MS);
        assert_eq!(c.mode(), Mode::Bending);
        assert!(c
            .take_notices()
            .contains(&Notice::ModeSwitched(Mode::Bending)));
    }

    #[test]
    fn watchdog_and_estop_hold() {
        let mut c = ctl();
        c.update(&fb(0.8, clutch::RELEASED), 1000 * MS);
        c.on_command(&cmd(1, 1000 * MS, 0.6, 0), 1000 * MS).unwrap();
        c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), None);
        let m = c.commands(1200 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Watchdog));
        assert!(
            (m.motors[1].position_rad - 1.2).abs() < 1e-12,
            "holds where it is"
        );
        c.on_command(&cmd(2, 1200 * MS, 0.6, 0), 1200 * MS).unwrap();
        c.estop();
        c.commands(1201 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::EStop));
        c.reset(1202 * MS);
        c.commands(1203 * MS);
        assert_eq!(
            c.hold_reason(),
            Some(HoldReason::NoCommand),
            "old commands ignored"
        );
        c.on_command(&cmd(3, 1204 * MS, 0.6, 0), 1204 * MS).unwrap();
        c.commands(1205 * MS);
        assert_eq!(c.hold_reason(), None);
    }

    fn fb_at(phi: f64, theta: f64) -> Feedback {
        let mut f = fb(theta, clutch::RELEASED);
        f.motors[0].position_rad = phi;
        f
    }

    #[test]
    fn phi_past_pi_is_held_where_it_is_not_a_turn_away() {
        let mut c = ctl();
        // The base motor slightly past +π (it may overshoot its command): φ is the motor's
        // own angle, and a hold keeps it there instead of commanding −π + 0.01.
        let s = c.update(&fb_at(std::f64::consts::PI + 0.01, 0.8), 1000 * MS);
        assert!((s.phi_rad - (std::f64::consts::PI + 0.01)).abs() < 1e-12);
        c.estop();
        let m = c.commands(1001 * MS);
        let base = m.motors[0].position_rad;
        assert!(
            (base - std::f64::consts::PI).abs() < 0.011,
            "hold at the motor's angle (clamped to φmax = π), got {base}"
        );
    }

    #[test]
    fn non_finite_feedback_latches_a_hold_at_the_last_finite_position() {
        let mut c = ctl();
        c.update(&fb_at(0.3, 0.8), 1000 * MS);
        // A NaN θ must neither pass the interlock nor become a hold at 0.
        let mut bad = fb_at(0.3, 0.8);
        bad.motors[1].position_rad = f64::NAN;
        bad.motors[2].position_rad = f64::NAN;
        let s = *c.update(&bad, 1001 * MS);
        assert!(s.theta_rad.is_finite() && (s.theta_rad - 0.8).abs() < 1e-12);
        assert_ne!(s.fault_flags & fault::ENCODER, 0);
        c.on_command(&cmd(1, 1001 * MS, 0.0, MODE_REQUEST_BENDING), 1001 * MS)
            .unwrap();
        let m = c.commands(1002 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        assert!(
            (m.motors[1].position_rad - 1.2).abs() < 1e-12,
            "{:?}",
            m.motors[1]
        );
        assert!((m.motors[0].position_rad - 0.3).abs() < 1e-12);
        assert_eq!(
            m.clutch,
            clutch_request::KEEP,
            "no clutch switch on NaN feedback"
        );
        // Good feedback again does not release the hold: only a reset does.
        c.update(&fb_at(0.3, 0.8), 1003 * MS);
        c.on_command(&cmd(2, 1003 * MS, 0.6, 0), 1003 * MS).unwrap();
        c.commands(1004 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        c.reset(1005 * MS);
        c.update(&fb_at(0.3, 0.8), 1006 * MS);
        c.on_command(&cmd(3, 1006 * MS, 0.6, 0), 1006 * MS).unwrap();
        c.commands(1007 * MS);
        assert_eq!(c.hold_reason(), None);
    }

    #[test]
    fn a_pair_mismatch_latches_a_hold() {
        let mut c = ctl();
        let mut f = fb_at(0.0, 0.8);
        f.motors[2].position_rad += 0.2; // 0.1 rad of joint angle apart at ratio 1.5
        let s = *c.update(&f, 1000 * MS);
        assert_ne!(s.fault_flags & fault::PAIR_MISMATCH, 0);
        c.on_command(&cmd(1, 1000 * MS, 0.6, 0), 1000 * MS).unwrap();
        c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        assert!(c.feedback_fault().unwrap().contains("disagree"));
    }

    #[test]
    fn a_latched_driver_fault_holds_until_a_reset() {
        let mut c = ctl();
        c.update(&fb_at(0.2, 0.8), 1000 * MS);
        c.latch_fault(fault::DRIVER, "bus off");
        c.update(&fb_at(0.2, 0.8), 1002 * MS);
        c.on_command(&cmd(1, 1002 * MS, 0.6, 0), 1002 * MS).unwrap();
        c.commands(1003 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        assert_ne!(c.state().fault_flags & fault::DRIVER, 0);
        c.reset(1004 * MS);
        c.update(&fb_at(0.2, 0.8), 1005 * MS);
        c.on_command(&cmd(2, 1005 * MS, 0.6, 0), 1005 * MS).unwrap();
        c.commands(1006 * MS);
        assert_eq!(c.hold_reason(), None);
    }

    #[test]
    fn future_backward_and_stale_commands_are_dropped_and_the_watchdog_counts_from_receipt() {
        let mut c = ctl();
        c.update(&fb(0.8, clutch::RELEASED), 1000 * MS);
        // A stamp in the future used to switch the watchdog off (age = now − stamp saturated to 0).
        assert!(matches!(
            c.on_command(&cmd(1, 5000 * MS, 0.6, 0), 1000 * MS),
            Err(Dropped::Future { .. })
        ));
        c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::NoCommand));
        // Older than the watchdog age when it arrives: never followed.
        assert!(matches!(
            c.on_command(&cmd(2, 800 * MS, 0.6, 0), 1000 * MS),
            Err(Dropped::Stale { .. })
        ));
        // Stamped 90 ms before it arrived: taken, and the 100 ms watchdog runs from receipt.
        c.on_command(&cmd(3, 910 * MS, 0.6, 0), 1000 * MS).unwrap();
        c.commands(1050 * MS);
        assert_eq!(c.hold_reason(), None, "50 ms after receipt");
        c.commands(1101 * MS);
        assert_eq!(
            c.hold_reason(),
            Some(HoldReason::Watchdog),
            "101 ms after receipt"
        );
        // A newer one resumes; one stamped before it is dropped, not followed.
        c.on_command(&cmd(4, 1100 * MS, 0.7, 0), 1101 * MS).unwrap();
        assert!(matches!(
            c.on_command(&cmd(5, 1099 * MS, 0.1, 0), 1102 * MS),
            Err(Dropped::Backward { .. })
        ));
        let m = c.commands(1103 * MS);
        assert_eq!(c.hold_reason(), None);
        assert!(
            (m.motors[1].position_rad - 0.7 * 1.5).abs() < 1e-12,
            "{:?}",
            m.motors[1]
        );
    }

    #[test]
    fn a_clutch_with_a_sensor_needs_a_sensed_state_and_a_timeout_latches() {
        let mut p = ModuleParams::new(&ArmSpec::demo_two_units(), 1).unwrap();
        p.clutch_sensor = true;
        let mut c = Controller::new(p.clone(), ControllerConfig::default());
        // A commanded (unsensed) "engaged" does not switch the mode: it faults.
        c.update(&fb(0.0, clutch::ENGAGED), 1000 * MS);
        assert_eq!(c.mode(), Mode::Prismatic);
        c.on_command(&cmd(1, 1000 * MS, 0.0, 0), 1000 * MS).unwrap();
        c.commands(1001 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        assert!(
            c.feedback_fault().unwrap().contains("unsensed"),
            "{:?}",
            c.feedback_fault()
        );
        // A sensed one does.
        let mut c = Controller::new(p, ControllerConfig::default());
        c.update(&fb(0.0, clutch::ENGAGED | clutch::SENSED), 1000 * MS);
        assert_eq!(c.mode(), Mode::Bending);
        assert_eq!(c.feedback_fault(), None);
        // A clutch that never gets there: the timeout latches, and the next command (with no
        // mode request) does not clear it; a reset does.
        let mut c = ctl();
        c.update(&fb(0.0, clutch::RELEASED), 1000 * MS);
        c.on_command(&cmd(1, 1000 * MS, 0.0, MODE_REQUEST_BENDING), 1000 * MS)
            .unwrap();
        c.commands(1001 * MS);
        c.update(&fb(0.0, clutch::MOVING), 1002 * MS);
        c.update(&fb(0.0, clutch::MOVING), 2100 * MS);
        assert!(c
            .take_notices()
            .contains(&Notice::ClutchTimeout(Mode::Bending)));
        c.on_command(&cmd(2, 2100 * MS, 0.3, 0), 2100 * MS).unwrap();
        c.commands(2101 * MS);
        assert_eq!(c.hold_reason(), Some(HoldReason::Fault));
        let s = c.update(&fb(0.0, clutch::RELEASED), 2102 * MS);
        assert_ne!(s.fault_flags & fault::CLUTCH, 0);
        c.reset(2103 * MS);
        c.update(&fb(0.0, clutch::RELEASED), 2104 * MS);
        c.on_command(&cmd(3, 2104 * MS, 0.3, 0), 2104 * MS).unwrap();
        c.commands(2105 * MS);
        assert_eq!(c.hold_reason(), None);
    }

    /// Any f64, the awkward ones often.
    fn any_value() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            4 => -10.0f64..10.0,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(1e300),
            1 => Just(-1e300),
        ]
    }

    proptest::proptest! {
        /// Whatever the command stream (any control code, NaN, ±inf, huge values, mode
        /// requests) and wherever the joints are, what reaches the plugin stays inside the
        /// position, velocity and torque limits, and velocity or torque never push a joint that is
        /// at a limit further out.
        #[test]
        fn commands_reaching_the_plugin_never_leave_the_limits(
            steps in proptest::collection::vec(
                (any_value(), any_value(), any_value(), any_value(), any_value(), any_value(),
                 0u8..8, 0u8..4, -0.5f64..3.8, -3.5f64..3.5),
                1..40,
            )
        ) {
            let mut c = ctl();
            let p = c.params().clone();
            let mut t = 1000 * MS;
            for (i, (q0, q1, v0, v1, f0, f1, control, mode_req, theta, phi)) in
                steps.into_iter().enumerate()
            {
                c.update(&fb_at(phi, theta), t);
                let k = ModuleCommand {
                    header: Header { sequence: i as u64 + 1, stamp_ns: t },
                    control,
                    mode_request: mode_req,
                    phi_rad: q0,
                    theta_rad: q1,
                    phi_rate_rad_s: v0,
                    theta_rate_rad_s: v1,
                    phi_torque_ff_nm: f0,
                    theta_torque_ff_nm: f1,
                    ..ModuleCommand::default()
                };
                let _ = c.on_command(&k, t);
                t += MS;
                let out = c.commands(t);
                let mode = c.mode();
                let (lo, hi) = p.theta_range(mode);
                let (drive, ratio) = p.drive(mode);
                let (x_phi, x_theta) = (c.state().phi_rad, c.state().theta_rad);
                let eps = 1e-9;
                for (j, m) in out.motors().iter().enumerate() {
                    proptest::prop_assert!(m.mode <= motor_mode::TORQUE, "mode {}", m.mode);
                    for v in [m.position_rad, m.velocity_rad_s, m.torque_nm] {
                        proptest::prop_assert!(v.is_finite(), "motor {j}: {m:?}");
                    }
                    proptest::prop_assert!(m.torque_nm.abs() <= m.max_torque_nm + eps);
                    proptest::prop_assert!(m.max_torque_nm <= p.motor_peak_nm[j] + eps);
                    proptest::prop_assert!(m.velocity_rad_s.abs() <= m.max_velocity_rad_s + eps);
                }
                let base = out.motors()[p.base];
                proptest::prop_assert!(
                    base.position_rad >= p.phi_range.0 - eps && base.position_rad <= p.phi_range.1 + eps
                );
                proptest::prop_assert!(base.velocity_rad_s.abs() <= p.phi_rate_max + eps);
                for &d in drive {
                    let m = out.motors()[d];
                    let q = m.position_rad / ratio;
                    proptest::prop_assert!(q >= lo - eps && q <= hi + eps, "θ target {q} outside [{lo}, {hi}]");
                    proptest::prop_assert!(m.velocity_rad_s.abs() <= p.theta_rate_max * ratio + eps);
                }
                // At or beyond a limit, velocity and torque control only point back inside.
                let outward = |x: f64, lo: f64, hi: f64, v: f64| (x >= hi && v > 0.0) || (x <= lo && v < 0.0);
                if base.mode == motor_mode::VELOCITY {
                    proptest::prop_assert!(!outward(x_phi, p.phi_range.0, p.phi_range.1, base.velocity_rad_s));
                }
                if base.mode == motor_mode::TORQUE {
                    proptest::prop_assert!(!outward(x_phi, p.phi_range.0, p.phi_range.1, base.torque_nm));
                }
                for &d in drive {
                    let m = out.motors()[d];
                    if m.mode == motor_mode::VELOCITY {
                        proptest::prop_assert!(!outward(x_theta, lo, hi, m.velocity_rad_s), "{m:?} at θ {x_theta}");
                    }
                    if m.mode == motor_mode::TORQUE {
                        proptest::prop_assert!(!outward(x_theta, lo, hi, m.torque_nm), "{m:?} at θ {x_theta}");
                    }
                }
            }
        }
    }

    #[test]
    fn velocity_toward_a_limit_ramps_down_across_the_soft_zone() {
        let mut c = ctl();
        let p = c.params().clone();
        let hi = p.phi_range.1;
        let mut k = cmd(1, 1000 * MS, 0.8, 0);
        k.control = Control::Velocity as u8;
        k.phi_rate_rad_s = p.phi_rate_max;
        // Half-way into the 0.1 rad zone below φmax: half the rate limit; at φmax: none.
        for (phi, expect) in [(hi - 0.5, 1.0), (hi - 0.05, 0.5), (hi, 0.0)] {
            c.update(&fb_at(phi, 0.8), 1000 * MS);
            c.on_command(&k, 1000 * MS).unwrap();
            let m = c.commands(1001 * MS);
            let got = m.motors[p.base].velocity_rad_s / p.phi_rate_max;
            assert!(
                (got - expect).abs() < 1e-9,
                "φ {phi}: {got} of the rate limit, want {expect}"
            );
        }
        // Away from the limit is always allowed.
        k.phi_rate_rad_s = -p.phi_rate_max;
        c.update(&fb_at(hi, 0.8), 1000 * MS);
        c.on_command(&k, 1000 * MS).unwrap();
        assert_eq!(
            c.commands(1001 * MS).motors[p.base].velocity_rad_s,
            -p.phi_rate_max
        );
    }
}
