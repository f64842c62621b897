//! The request/reply exchange: sending requests (each remembered as pending with its deadline),
//! matching received frames to them, and applying replies to the measured state.

use super::{wire_to_rad, ClutchState, DriverError, MissingReply, ModuleDriver, Pending, Target};
use crate::clutch::{parse_io_input_reply, parse_io_reply, ClutchOutput};
use crate::transport::{Transport, TransportError};
use pbt_myactuator_protocol::{decode, Address, Frame, Message, Reply, Request};

impl<T: Transport> ModuleDriver<T> {
    pub(super) fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        self.bus.send(frame)?;
        self.state.stats.sent += 1;
        Ok(())
    }

    pub(super) fn send_motor(
        &mut self,
        i: usize,
        r: &Request,
        critical: bool,
    ) -> Result<(), TransportError> {
        let id = self.motors[i].cfg.id;
        self.send(&r.encode(Address::Motor(id)))?;
        let deadline = self.bus.now() + self.cfg.reply_timeout;
        self.pending.push(Pending {
            target: Target::Motor {
                idx: i,
                command: r.command(),
            },
            cycle: self.state.cycle,
            deadline,
            critical,
        });
        Ok(())
    }

    /// Sends `reqs` at once and waits for every reply (lifecycle steps, not the cyclic path).
    pub(super) fn exchange(
        &mut self,
        during: &'static str,
        reqs: &[(usize, Request)],
    ) -> Result<Vec<(usize, Reply)>, DriverError> {
        self.pending.clear();
        for (i, r) in reqs {
            self.send_motor(*i, r, true)?;
        }
        let mut out = Vec::new();
        let keep = |d: &mut Self, f: &Frame, out: &mut Vec<(usize, Reply)>| {
            if let Some((p, r)) = d.match_reply(f) {
                if let Target::Motor { idx, .. } = p.target {
                    out.push((idx, r));
                }
            }
        };
        while let Some(deadline) = self.pending.iter().map(|p| p.deadline).min() {
            let now = self.bus.now();
            if now >= deadline {
                // Late to look (a descheduled thread): what has arrived still counts.
                while !self.pending.is_empty() {
                    match self.bus.try_recv()? {
                        Some(f) => keep(self, &f, &mut out),
                        None => break,
                    }
                }
                break;
            }
            if let Some(f) = self.bus.recv_timeout(deadline - now)? {
                keep(self, &f, &mut out);
            }
        }
        let missing: Vec<MissingReply> = self
            .pending
            .drain(..)
            .filter_map(|p| match p.target {
                Target::Motor { idx, command } => Some((idx, command)),
                Target::Io { .. } | Target::IoInput => None,
            })
            .map(|(idx, command)| MissingReply {
                motor: self.state.motors[idx].label,
                command,
            })
            .collect();
        if missing.is_empty() {
            Ok(out)
        } else {
            Err(DriverError::NoReply {
                during,
                missing,
                timeout: self.cfg.reply_timeout,
            })
        }
    }

    /// Matches a received frame to the oldest pending request it answers.
    pub(super) fn match_reply(&mut self, f: &Frame) -> Option<(Pending, Reply)> {
        if let ClutchOutput::IoNode { request_id, .. } = self.cfg.clutch {
            if let Some((_, level)) = parse_io_input_reply(f, request_id) {
                let pos = self
                    .pending
                    .iter()
                    .position(|p| p.target == Target::IoInput);
                match (pos, &self.cfg.clutch_sensor) {
                    (Some(k), Some(sensor)) => {
                        self.pending.remove(k);
                        self.state.stats.replies += 1;
                        self.state.clutch = if sensor.engaged(level) {
                            ClutchState::Engaged
                        } else {
                            ClutchState::Released
                        };
                        self.state.clutch_sensed = true;
                    }
                    _ => self.state.stats.unexpected += 1,
                }
                return None;
            }
            if let Some((_, on)) = parse_io_reply(f, request_id) {
                let engage = self.cfg.clutch.level(true) == on;
                let pos = self
                    .pending
                    .iter()
                    .position(|p| p.target == Target::Io { engage });
                return match pos {
                    Some(k) => {
                        self.pending.remove(k);
                        self.state.stats.replies += 1;
                        // The output switched; with a sensor, only the sensor says where
                        // the clutch is.
                        if self.cfg.clutch_sensor.is_none() {
                            self.state.clutch = if engage {
                                ClutchState::Engaged
                            } else {
                                ClutchState::Released
                            };
                        }
                        None
                    }
                    None => {
                        self.state.stats.unexpected += 1;
                        None
                    }
                };
            }
        }
        let (from, reply) = match decode(f) {
            Ok(Message::Reply { from, reply }) => (from, reply),
            Ok(Message::Request { .. }) => {
                // Another host on the bus; not for us.
                self.state.stats.unexpected += 1;
                return None;
            }
            Err(_) => {
                self.state.stats.invalid += 1;
                return None;
            }
        };
        let Some(idx) = self.motors.iter().position(|m| m.cfg.id == from) else {
            self.state.stats.unexpected += 1;
            return None;
        };
        let command = reply.command();
        let pos = self
            .pending
            .iter()
            .position(|p| p.target == Target::Motor { idx, command });
        match pos {
            Some(k) => {
                self.state.stats.replies += 1;
                Some((self.pending.remove(k), reply))
            }
            None => {
                self.state.stats.unexpected += 1;
                None
            }
        }
    }

    /// Applies a reply of motor `i` to a request of `cycle`.
    pub(super) fn apply(&mut self, i: usize, r: &Reply, cycle: u64) {
        let m = &mut self.motors[i];
        let s = &mut self.state.motors[i];
        let dir = m.cfg.direction;
        if let Some(fb) = r.feedback() {
            s.temperature_c = f64::from(fb.temperature_c);
            s.current_a = dir * fb.iq_a();
            s.torque_nm = s.current_a * m.cfg.torque_constant_nm_per_a;
            s.velocity_rad_s = dir * f64::from(fb.speed_dps).to_radians();
            if !self.cfg.multi_turn_feedback {
                m.last_wire_deg = f64::from(fb.angle_deg);
                s.position_rad = wire_to_rad(&m.cfg, m.last_wire_deg);
                s.position_cycle = Some(cycle);
            }
        }
        match *r {
            Reply::MultiTurnAngle { angle_centideg } => {
                m.last_wire_deg = f64::from(angle_centideg) / 100.0;
                s.position_rad = wire_to_rad(&m.cfg, m.last_wire_deg);
                s.position_cycle = Some(cycle);
            }
            Reply::Status1(st) => {
                s.temperature_c = f64::from(st.temperature_c);
                s.errors = st.errors;
                s.brake_released = Some(st.brake_released);
                s.voltage_v = Some(st.voltage_v());
            }
            Reply::Model(name) => s.model = name,
            Reply::FirmwareDate(date) => s.firmware = date,
            _ => {}
        }
        s.enabled = m.commanded && !m.off_sent && s.errors.is_empty();
    }
}
