//! The cyclic path: [`ModuleDriver::write`] sends a cycle's requests without waiting,
//! [`ModuleDriver::read`] takes the replies that have arrived and judges deadlines,
//! [`ModuleDriver::cycle`] does both and waits for the cycle's replies.

use super::{
    rad_to_wire, ClutchRequest, ClutchState, DriverError, FaultReason, ModuleCommand, ModuleDriver,
    ModuleState, Pending, Phase, Setpoint, Target,
};
use crate::clutch::{
    io_read_frame, io_request_frame, read_gpio, write_gpio, ClutchOutput, ClutchSensor,
};
use crate::transport::Transport;
use pbt_myactuator_protocol::{Frame, Reply, Request};
use std::time::Duration;

impl<T: Transport> ModuleDriver<T> {
    fn motion_request(&mut self, i: usize, sp: Setpoint) -> Result<Request, DriverError> {
        let m = &self.motors[i].cfg;
        let finite = |what: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DriverError::Command {
                    reason: format!("{}: {what} is {v}", self.state.motors[i].label),
                })
            }
        };
        // The torque limit in force after this command (0 = none); `Keep` keeps the last.
        let mut limit = 0.0;
        let r = match sp {
            Setpoint::Keep => Request::ReadStatus2,
            Setpoint::Off => {
                if self.motors[i].off_sent {
                    Request::ReadStatus2
                } else {
                    self.motors[i].off_sent = true;
                    Request::Shutdown
                }
            }
            Setpoint::Position {
                position_rad,
                max_velocity_rad_s,
                max_torque_nm,
            } => {
                limit = finite("max_torque_nm", max_torque_nm)?.abs();
                let p = finite("position_rad", position_rad)?;
                let v = finite("max_velocity_rad_s", max_velocity_rad_s)?
                    .abs()
                    .to_degrees();
                let v = if v > 0.0 {
                    v.ceil().max(1.0)
                } else {
                    self.cfg.speed_limit_dps
                };
                Request::position(rad_to_wire(m, p), v.min(65535.0))?
            }
            Setpoint::Velocity { velocity_rad_s } => Request::speed(
                m.direction * finite("velocity_rad_s", velocity_rad_s)?.to_degrees(),
            )?,
            Setpoint::Torque { torque_nm } => {
                let iq = m.direction * finite("torque_nm", torque_nm)? / m.torque_constant_nm_per_a;
                Request::torque(iq.clamp(-m.max_current_a, m.max_current_a))?
            }
        };
        if !matches!(sp, Setpoint::Keep) && limit != self.motors[i].torque_limit_nm {
            self.motors[i].torque_limit_nm = limit;
            self.motors[i].over_torque = 0;
        }
        if !matches!(sp, Setpoint::Keep | Setpoint::Off) {
            self.motors[i].off_sent = false;
            self.motors[i].commanded = true;
        }
        Ok(r)
    }

    /// Sends one cycle's requests (never waits). In the fault state it sends only reads and
    /// returns the fault.
    pub fn write(&mut self, cmd: &ModuleCommand) -> Result<(), DriverError> {
        self.require("write", &[Phase::Active, Phase::Fault])?;
        let n = self.motors.len();
        if cmd.motors.len() != n {
            return Err(DriverError::Command {
                reason: format!("{} setpoints for {n} motors", cmd.motors.len()),
            });
        }
        let faulted = self.phase == Phase::Fault;
        let now = self.bus.now();
        let watchdog = Duration::from_millis(u64::from(self.cfg.comm_watchdog_ms));
        if let (false, Some(t)) = (faulted, self.last_sent) {
            let gap = now.saturating_sub(t);
            if gap >= watchdog {
                self.raise(FaultReason::Silent { gap, watchdog });
                return Err(self.fault_error());
            }
        }
        // Throttle whole cycles, never single motors: the two motors of a drive stay in the
        // same cycle, and the motors with high IDs (which lose arbitration) are not starved.
        let mut in_flight: Vec<u64> = self
            .pending
            .iter()
            .filter(|p| p.critical)
            .map(|p| p.cycle)
            .collect();
        in_flight.sort_unstable();
        in_flight.dedup();
        if in_flight.len() >= self.cfg.max_in_flight as usize {
            self.state.stats.skipped += 1;
            return if faulted {
                Err(self.fault_error())
            } else {
                Ok(())
            };
        }
        let mut requests = Vec::with_capacity(n);
        for (i, sp) in cmd.motors.iter().enumerate() {
            requests.push(if faulted {
                Request::ReadStatus2
            } else {
                self.motion_request(i, *sp)?
            });
        }
        self.state.cycle += 1;
        let cycle = self.state.cycle;
        let every = u64::from(self.cfg.status_every);
        let mut frames: [Vec<(usize, Request)>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for (i, r) in requests.iter().enumerate() {
            frames[0].push((i, *r));
            if self.cfg.multi_turn_feedback {
                frames[1].push((i, Request::ReadMultiTurnAngle));
            }
            if faulted || (cycle + i as u64) % every == 0 {
                frames[2].push((i, Request::ReadStatus1));
            }
        }
        // Every motor's command first, so that the two motors of a drive get theirs back to
        // back on the bus; then the angles; then the status reads.
        let mut result = Ok(());
        for (i, r) in frames.iter().flatten() {
            if let Err(e) = self.send_motor(*i, r, true) {
                self.raise(FaultReason::Transport {
                    message: e.to_string(),
                });
                result = Err(DriverError::Transport(e));
                break;
            }
        }
        if result.is_ok() {
            self.last_sent = Some(now);
        }
        if result.is_ok() && !faulted {
            result = self.write_clutch(cmd.clutch);
        }
        if result.is_ok() {
            result = self.sense_clutch();
        }
        if result.is_ok() && faulted {
            return Err(self.fault_error());
        }
        result
    }

    /// Reads the clutch's sensor, if it has one: the GPIO line at once, the IO node's input
    /// through a request answered within the reply timeout.
    fn sense_clutch(&mut self) -> Result<(), DriverError> {
        let (ClutchOutput::IoNode { request_id, .. }, Some(ClutchSensor::IoInput { channel, .. })) =
            (&self.cfg.clutch, &self.cfg.clutch_sensor)
        else {
            if let Some(sensor @ ClutchSensor::Gpio { value_path, .. }) = &self.cfg.clutch_sensor {
                return match read_gpio(value_path) {
                    Ok(level) => {
                        self.state.clutch = if sensor.engaged(level) {
                            ClutchState::Engaged
                        } else {
                            ClutchState::Released
                        };
                        self.state.clutch_sensed = true;
                        Ok(())
                    }
                    Err(e) => {
                        let message = format!("clutch sensor {}: {e}", value_path.display());
                        self.raise(FaultReason::ClutchGpio { message });
                        Err(self.fault_error())
                    }
                };
            }
            return Ok(());
        };
        let (request_id, channel) = (*request_id, *channel);
        // One read in flight at a time: a slow node is caught by its deadline, not flooded.
        if self.pending.iter().any(|p| p.target == Target::IoInput) {
            return Ok(());
        }
        self.send(&io_read_frame(request_id, channel))?;
        let deadline = self.bus.now() + self.cfg.reply_timeout;
        self.pending.push(Pending {
            target: Target::IoInput,
            cycle: self.state.cycle,
            deadline,
            critical: true,
        });
        Ok(())
    }

    fn write_clutch(&mut self, req: ClutchRequest) -> Result<(), DriverError> {
        let engage = match req {
            ClutchRequest::Keep => return Ok(()),
            ClutchRequest::Engage => true,
            ClutchRequest::Release => false,
        };
        if self.clutch_target == Some(engage) {
            return Ok(());
        }
        match self.cfg.clutch.clone() {
            ClutchOutput::None => Err(DriverError::Command {
                reason: "a clutch switch was requested but this module has no [clutch] configured"
                    .to_string(),
            }),
            ClutchOutput::IoNode {
                request_id,
                channel,
                ..
            } => {
                let level = self.cfg.clutch.level(engage);
                self.send(&io_request_frame(request_id, channel, level))?;
                self.pending
                    .retain(|p| !matches!(p.target, Target::Io { .. }));
                let deadline = self.bus.now() + self.cfg.reply_timeout;
                self.pending.push(Pending {
                    target: Target::Io { engage },
                    cycle: self.state.cycle,
                    deadline,
                    critical: true,
                });
                self.clutch_target = Some(engage);
                if self.cfg.clutch_sensor.is_none() {
                    self.state.clutch = ClutchState::Switching { engage };
                }
                Ok(())
            }
            ClutchOutput::Gpio { value_path, .. } => {
                let level = self.cfg.clutch.level(engage);
                match write_gpio(&value_path, level) {
                    Ok(()) => {
                        self.clutch_target = Some(engage);
                        if self.cfg.clutch_sensor.is_none() {
                            self.state.clutch = if engage {
                                ClutchState::Engaged
                            } else {
                                ClutchState::Released
                            };
                        }
                        Ok(())
                    }
                    Err(e) => {
                        let message = format!("{}: {e}", value_path.display());
                        self.raise(FaultReason::ClutchGpio { message });
                        Err(self.fault_error())
                    }
                }
            }
        }
    }

    fn process(&mut self, f: &Frame) {
        let Some((p, r)) = self.match_reply(f) else {
            return;
        };
        let Target::Motor { idx, .. } = p.target else {
            return;
        };
        self.apply(idx, &r, p.cycle);
        if !p.critical {
            return;
        }
        if self.phase == Phase::Active
            && self.motors[idx].cfg.has_brake
            && self.state.motors[idx].brake_released == Some(false)
        {
            self.raise(FaultReason::BrakeLocked {
                motor: self.label(idx),
            });
        }
        if let Some(reason) = self.check_motor(idx) {
            self.raise(reason);
        }
        if r.feedback().is_some() {
            if let Some(reason) = self.check_torque(idx) {
                self.raise(reason);
            }
        }
        if matches!(r, Reply::MultiTurnAngle { .. })
            || (!self.cfg.multi_turn_feedback && r.feedback().is_some())
        {
            let d = self.motors[idx].drive;
            if let Some(reason) = self.check_pair(d) {
                self.raise(reason);
            }
        }
    }

    /// Faults on requests whose deadline is before `now`; call it after draining the frames
    /// that arrived by `now` (a thread preempted between the two must not see false timeouts).
    fn expire(&mut self, now: Duration) {
        let mut expired = Vec::new();
        self.pending.retain(|p| {
            if p.deadline < now {
                expired.push(*p);
                false
            } else {
                true
            }
        });
        for p in expired.into_iter().filter(|p| p.critical) {
            let reason = match p.target {
                Target::Motor { idx, command } => FaultReason::NoReply {
                    motor: self.label(idx),
                    command,
                    timeout: self.cfg.reply_timeout,
                },
                Target::Io { .. } | Target::IoInput => {
                    self.state.clutch = ClutchState::Unknown;
                    self.state.clutch_sensed = false;
                    FaultReason::ClutchNoReply {
                        request_id: match self.cfg.clutch {
                            ClutchOutput::IoNode { request_id, .. } => request_id,
                            _ => 0,
                        },
                        timeout: self.cfg.reply_timeout,
                    }
                }
            };
            self.raise(reason);
        }
    }

    /// Takes the replies that have arrived (never waits), checks timeouts, flags, temperatures
    /// and pairs, and returns the state, or the fault.
    pub fn read(&mut self) -> Result<&ModuleState, DriverError> {
        self.require("read", &[Phase::Active, Phase::Fault])?;
        // The clock first: everything due by `now` is then drained before deadlines are judged.
        let now = self.bus.now();
        loop {
            match self.bus.try_recv() {
                Ok(Some(f)) => self.process(&f),
                Ok(None) => break,
                Err(e) => {
                    self.raise(FaultReason::Transport {
                        message: e.to_string(),
                    });
                    break;
                }
            }
        }
        self.expire(now);
        self.update_drives();
        if self.phase == Phase::Fault {
            return Err(self.fault_error());
        }
        Ok(&self.state)
    }

    /// One blocking cycle: [`ModuleDriver::write`], wait until this cycle's replies are in (or
    /// their timeouts pass), then [`ModuleDriver::read`].
    pub fn cycle(&mut self, cmd: &ModuleCommand) -> Result<&ModuleState, DriverError> {
        match self.write(cmd) {
            Ok(()) | Err(DriverError::Fault(_)) => {}
            Err(e) => return Err(e),
        }
        let cycle = self.state.cycle;
        while let Some(deadline) = self
            .pending
            .iter()
            .filter(|p| p.cycle == cycle && p.critical)
            .map(|p| p.deadline)
            .min()
        {
            let now = self.bus.now();
            if now > deadline {
                break;
            }
            let wait = deadline - now + Duration::from_micros(1);
            match self.bus.recv_timeout(wait) {
                Ok(Some(f)) => self.process(&f),
                Ok(None) => {}
                Err(e) => {
                    self.raise(FaultReason::Transport {
                        message: e.to_string(),
                    });
                    break;
                }
            }
        }
        self.read()
    }
}
