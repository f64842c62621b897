//! A simulated MyActuator motor: the protocol's state machine and a first-order motion model.

use pbt_myactuator_protocol::{
    ErrorFlags, Feedback, FirmwareDate, ModelName, MotorId, PidGainsV3, PidIndex, PidLayout,
    PidParam, PidQuery, Reply, Request, Status1, Status3,
};
use std::time::Duration;

/// What a simulated motor is: identity, firmware and the figures of its motion model. Angles
/// and speeds at the output shaft.
#[derive(Debug, Clone, PartialEq)]
pub struct SimMotorSpec {
    /// Bus ID.
    pub id: MotorId,
    /// Model string answered to 0xB5.
    pub model: String,
    /// Firmware date answered to 0xB2.
    pub firmware: FirmwareDate,
    /// PID frame layout its firmware speaks.
    pub pid_layout: PidLayout,
    /// No-load output speed `[°/s]`.
    pub max_speed_dps: f64,
    /// Current limit `[A]`.
    pub max_current_a: f64,
    /// Time constant of the speed loop `[s]`.
    pub speed_time_constant_s: f64,
    /// Position-loop gain: commanded speed per degree of error `[1/s]`.
    pub position_gain_per_s: f64,
    /// Current per °/s² of acceleration (the rotor and load inertia) `[A·s²/°]`.
    pub current_per_accel: f64,
    /// Ambient temperature `[°C]`.
    pub ambient_c: f64,
    /// Heating rate per A² `[°C/(A²·s)]`.
    pub heating_c_per_a2_s: f64,
    /// Cooling time constant `[s]`.
    pub cooling_time_constant_s: f64,
    /// Temperature at which the motor raises over-temperature and turns its output off `[°C]`.
    pub over_temperature_c: f64,
    /// Supply voltage `[V]`.
    pub voltage_v: f64,
    /// Whether it has a holding brake (without one, 0x77/0x78 are answered and do nothing).
    pub has_brake: bool,
    /// Angle at power-on `[°]`.
    pub initial_angle_deg: f64,
    /// Multi-turn encoder pulses per output-shaft degree (0x60–0x64). A simulated figure: a
    /// 16-bit encoder on the motor shaft behind a 36:1 gearbox, 65 536 · 36 / 360; the real
    /// resolution depends on the model and is not taken from a data sheet.
    pub encoder_pulses_per_deg: f64,
}

impl SimMotorSpec {
    /// A MyActuator X6-40 (36:1, ~90 rpm at the output, 48 V), firmware of protocol V3.
    pub fn x6_40(id: MotorId) -> SimMotorSpec {
        SimMotorSpec {
            id,
            model: "X6S2V3".to_string(),
            firmware: FirmwareDate(20211110),
            pid_layout: PidLayout::V3,
            max_speed_dps: 540.0,
            max_current_a: 17.0,
            speed_time_constant_s: 0.015,
            position_gain_per_s: 25.0,
            current_per_accel: 2.0e-4,
            ambient_c: 25.0,
            heating_c_per_a2_s: 0.01,
            cooling_time_constant_s: 600.0,
            over_temperature_c: 85.0,
            voltage_v: 48.0,
            has_brake: true,
            initial_angle_deg: 0.0,
            encoder_pulses_per_deg: 65_536.0 * 36.0 / 360.0,
        }
    }

    /// A MyActuator X4-24 (36:1, ~100 rpm, 24 V), firmware of protocol V4.
    pub fn x4_24(id: MotorId) -> SimMotorSpec {
        SimMotorSpec {
            model: "X4S2V4".to_string(),
            firmware: FirmwareDate(20230815),
            pid_layout: PidLayout::V4,
            max_speed_dps: 600.0,
            max_current_a: 12.6,
            voltage_v: 24.0,
            ..SimMotorSpec::x6_40(id)
        }
    }
}

/// The closed loop a simulated motor runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimMode {
    /// Output off (after power-on, 0x80, a protection stop or the comm-loss watchdog).
    Off,
    /// 0xA4 / 0x81: go to `target_deg` at most `max_speed_dps`.
    Position {
        /// Target `[°]`.
        target_deg: f64,
        /// Speed limit `[°/s]`.
        max_speed_dps: f64,
    },
    /// 0xA2.
    Speed {
        /// Target `[°/s]`.
        target_dps: f64,
    },
    /// 0xA1.
    Torque {
        /// q-axis current `[A]`.
        iq_a: f64,
    },
}

/// One simulated motor. The bus advances it to each frame's arrival time, then lets it answer.
#[derive(Debug, Clone)]
pub struct SimMotor {
    spec: SimMotorSpec,
    t: Duration,
    angle_deg: f64,
    speed_dps: f64,
    iq_a: f64,
    temperature_c: f64,
    brake_released: bool,
    mode: SimMode,
    errors: u16,
    forced_errors: u16,
    watchdog_ms: u32,
    last_rx: Duration,
    watchdog_tripped: bool,
    silent: bool,
    jammed: bool,
    load_current_a: f64,
    pid_v3: PidGainsV3,
    pid_v4: [f32; 9],
    frames_received: u64,
    /// Moved from outside ([`SimMotor::set_external`]): the world's physics, not this model.
    external: bool,
    /// Multi-turn encoder zero offset in use `[pulses]`.
    encoder_offset: i64,
    /// Zero offset written to ROM, in use after the next reset `[pulses]`.
    rom_encoder_offset: i64,
}

impl SimMotor {
    /// A motor at power-on: output off, brake locked, at its initial angle.
    pub fn new(spec: SimMotorSpec, now: Duration) -> SimMotor {
        SimMotor {
            angle_deg: spec.initial_angle_deg,
            temperature_c: spec.ambient_c,
            t: now,
            speed_dps: 0.0,
            iq_a: 0.0,
            brake_released: !spec.has_brake,
            mode: SimMode::Off,
            errors: 0,
            forced_errors: 0,
            watchdog_ms: 0,
            last_rx: now,
            watchdog_tripped: false,
            silent: false,
            jammed: false,
            load_current_a: 0.0,
            pid_v3: PidGainsV3 {
                current_kp: 100,
                current_ki: 100,
                speed_kp: 50,
                speed_ki: 40,
                position_kp: 50,
                position_ki: 0,
            },
            pid_v4: [0.6, 0.02, 0.0, 0.3, 0.01, 0.0, 0.5, 0.0, 0.0],
            frames_received: 0,
            external: false,
            encoder_offset: 0,
            rom_encoder_offset: 0,
            spec,
        }
    }

    /// Its spec.
    pub fn spec(&self) -> &SimMotorSpec {
        &self.spec
    }

    /// Output-shaft angle `[°]`.
    pub fn angle_deg(&self) -> f64 {
        self.angle_deg
    }

    /// Output-shaft speed `[°/s]`.
    pub fn speed_dps(&self) -> f64 {
        self.speed_dps
    }

    /// q-axis current `[A]`.
    pub fn iq_a(&self) -> f64 {
        self.iq_a
    }

    /// Temperature `[°C]`.
    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }

    /// The loop it runs.
    pub fn mode(&self) -> SimMode {
        self.mode
    }

    /// True while the brake is released.
    pub fn brake_released(&self) -> bool {
        self.brake_released
    }

    /// Error flags it reports.
    pub fn errors(&self) -> ErrorFlags {
        ErrorFlags(self.errors | self.forced_errors)
    }

    /// Comm-loss watchdog timeout `[ms]`, 0 = off.
    pub fn watchdog_ms(&self) -> u32 {
        self.watchdog_ms
    }

    /// True when the comm-loss watchdog stopped the motor (until the next motion command).
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }

    /// Frames addressed to it so far (including broadcasts and ones it ignored while silent).
    pub fn frames_received(&self) -> u64 {
        self.frames_received
    }

    /// Its V3 gains (meaningful for a V3 motor).
    pub fn pid_v3(&self) -> PidGainsV3 {
        self.pid_v3
    }

    /// Its V4 gain at `index` (meaningful for a V4 motor).
    pub fn pid_v4(&self, index: PidIndex) -> f32 {
        self.pid_v4[index as usize - 1]
    }

    /// The multi-turn encoder's original position, without the zero offset (0x61) `[pulses]`.
    pub fn encoder_raw(&self) -> i64 {
        (self.angle_deg * self.spec.encoder_pulses_per_deg).round() as i64 + self.encoder_offset
    }

    /// The encoder zero offset written to ROM, in use after the next reset `[pulses]`.
    pub fn rom_encoder_offset(&self) -> i64 {
        self.rom_encoder_offset
    }

    /// Sets the angle, e.g. to start elsewhere than at zero `[°]`.
    pub fn set_angle_deg(&mut self, angle_deg: f64) {
        self.angle_deg = angle_deg;
    }

    /// Shifts the encoder by `offset_deg` (a slipping coupling or a lost multi-turn count).
    pub fn inject_angle_offset(&mut self, offset_deg: f64) {
        self.angle_deg += offset_deg;
        if let SimMode::Position { target_deg, .. } = &mut self.mode {
            *target_deg += offset_deg;
        }
    }

    /// Sets the temperature `[°C]`; over the limit it raises over-temperature and turns off.
    pub fn set_temperature_c(&mut self, t: f64) {
        self.temperature_c = t;
        self.update_errors();
    }

    /// Error bits it reports in addition to its own (a fault the model does not produce).
    pub fn force_errors(&mut self, flags: u16) {
        self.forced_errors = flags;
        self.update_errors();
    }

    /// A silent motor receives but never answers (unplugged, or its CAN transceiver died).
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    /// A jammed output shaft does not move whatever the motor does.
    pub fn set_jammed(&mut self, jammed: bool) {
        self.jammed = jammed;
    }

    /// A constant load, as the current it takes to hold it `[A]` (gravity on the link).
    pub fn set_load_current_a(&mut self, a: f64) {
        self.load_current_a = a;
    }

    /// Hands the motion to an outside model (the simulated world): the motor keeps its
    /// protocol — modes, brake, watchdog, errors, PID tables, encoder — but no longer follows
    /// its own model or heats by itself; [`SimMotor::set_measured`] says where it is, and in
    /// between it goes on at the measured speed.
    pub fn set_external(&mut self, external: bool) {
        self.external = external;
    }

    /// True when an outside model moves it.
    pub fn is_external(&self) -> bool {
        self.external
    }

    /// What the outside model measured: angle `[°]`, speed `[°/s]`, q-axis current `[A]`,
    /// temperature `[°C]` (as the motor reports them, on its side of any mirroring).
    pub fn set_measured(&mut self, angle_deg: f64, speed_dps: f64, iq_a: f64, temperature_c: f64) {
        self.angle_deg = angle_deg;
        self.speed_dps = speed_dps;
        self.iq_a = iq_a;
        self.temperature_c = temperature_c;
        self.update_errors();
    }

    fn update_errors(&mut self) {
        let over = self.spec.over_temperature_c;
        if self.temperature_c >= over {
            self.errors |= ErrorFlags::OVER_TEMPERATURE;
        } else if self.temperature_c < over - 5.0 {
            self.errors &= !ErrorFlags::OVER_TEMPERATURE;
        }
        if self.errors() != ErrorFlags::NONE {
            // Protection: a motor with an error turns its output off.
            self.mode = SimMode::Off;
        }
    }

    /// Integrates the motion up to `t`.
    pub fn advance(&mut self, t: Duration) {
        while self.t < t {
            // The watchdog fires at last_rx + timeout, if that falls in this step.
            let mut end = t.min(self.t + Duration::from_micros(500));
            let expiry = (self.watchdog_ms > 0 && !self.watchdog_tripped)
                .then(|| self.last_rx + Duration::from_millis(u64::from(self.watchdog_ms)));
            if let Some(x) = expiry {
                if x <= self.t {
                    self.trip_watchdog();
                    continue;
                }
                end = end.min(x);
            }
            let dt = (end - self.t).as_secs_f64();
            self.step(dt);
            self.t = end;
        }
    }

    fn trip_watchdog(&mut self) {
        self.watchdog_tripped = true;
        self.mode = SimMode::Off;
        if self.spec.has_brake {
            self.brake_released = false;
        }
    }

    fn step(&mut self, dt: f64) {
        if self.external {
            // Between two measurements the shaft goes on at the measured speed, so that motors
            // read at different moments of one cycle agree as the world's do.
            self.angle_deg += self.speed_dps * dt;
            self.update_errors();
            return;
        }
        let s = &self.spec;
        let (desired_dps, iq_cmd) = match self.mode {
            SimMode::Off => (0.0, None),
            SimMode::Position {
                target_deg,
                max_speed_dps,
            } => {
                let v = (target_deg - self.angle_deg) * s.position_gain_per_s;
                let lim = max_speed_dps.min(s.max_speed_dps);
                (v.clamp(-lim, lim), None)
            }
            SimMode::Speed { target_dps } => {
                (target_dps.clamp(-s.max_speed_dps, s.max_speed_dps), None)
            }
            SimMode::Torque { iq_a } => {
                let iq = iq_a.clamp(-s.max_current_a, s.max_current_a);
                // Free running: speed follows the net current, proportional up to no-load speed.
                (
                    ((iq - self.load_current_a) / s.max_current_a) * s.max_speed_dps,
                    Some(iq),
                )
            }
        };
        let k = 1.0 - (-dt / s.speed_time_constant_s).exp();
        let blocked = self.jammed || (s.has_brake && !self.brake_released);
        let old = self.speed_dps;
        let new = if blocked {
            0.0
        } else if matches!(self.mode, SimMode::Off) {
            old * (1.0 - k)
        } else {
            old + (desired_dps - old) * k
        };
        let accel = if dt > 0.0 {
            (desired_dps - old) * k / dt
        } else {
            0.0
        };
        self.iq_a = match (self.mode, iq_cmd) {
            (SimMode::Off, _) => 0.0,
            (_, Some(iq)) => iq,
            _ => {
                let push = if blocked {
                    // Against a jam or brake the position error winds the current up.
                    (desired_dps / s.max_speed_dps) * s.max_current_a
                } else {
                    accel * s.current_per_accel
                };
                (push + self.load_current_a).clamp(-s.max_current_a, s.max_current_a)
            }
        };
        self.speed_dps = new;
        self.angle_deg += 0.5 * (old + new) * dt;
        let heat = s.heating_c_per_a2_s * self.iq_a * self.iq_a;
        let cool = (self.temperature_c - s.ambient_c) / s.cooling_time_constant_s;
        self.temperature_c += (heat - cool) * dt;
        self.update_errors();
    }

    fn feedback(&self) -> Feedback {
        Feedback {
            temperature_c: sat_i8(self.temperature_c),
            iq_centiamps: sat_i16(self.iq_a * 100.0),
            speed_dps: sat_i16(self.speed_dps),
            angle_deg: sat_i16(self.angle_deg),
        }
    }

    fn status1(&self) -> Status1 {
        Status1 {
            temperature_c: sat_i8(self.temperature_c),
            brake_released: self.brake_released,
            voltage_decivolts: (self.spec.voltage_v * 10.0).round().clamp(0.0, 65535.0) as u16,
            errors: self.errors(),
        }
    }

    /// Status 3. The model has only the q-axis current: the phases are reported as balanced
    /// sinusoidal currents of that amplitude at electrical angle 0 (A = iq, B = C = −iq/2).
    fn status3(&self) -> Status3 {
        let a = sat_i16(self.iq_a * 100.0);
        let bc = sat_i16(-self.iq_a * 50.0);
        Status3 {
            temperature_c: sat_i8(self.temperature_c),
            phase_centiamps: [a, bc, bc],
        }
    }

    /// 0x76, as a power cycle: output off, brake locked, watchdog off, and the encoder zero
    /// written to ROM in use (the shaft stays where it is, the angle it reports moves).
    fn reset(&mut self) {
        let shift = self.rom_encoder_offset - self.encoder_offset;
        self.angle_deg -= shift as f64 / self.spec.encoder_pulses_per_deg;
        self.encoder_offset = self.rom_encoder_offset;
        self.mode = SimMode::Off;
        self.speed_dps = 0.0;
        self.iq_a = 0.0;
        self.brake_released = !self.spec.has_brake;
        self.watchdog_ms = 0;
        self.watchdog_tripped = false;
    }

    /// Handles a request arriving at `t` (advance first); the reply, if it answers.
    pub fn handle(&mut self, t: Duration, request: &Request) -> Option<Reply> {
        self.advance(t);
        self.frames_received += 1;
        if self.silent {
            return None;
        }
        self.last_rx = t;
        let protected = self.errors() != ErrorFlags::NONE;
        let motion = |m: &mut SimMotor, mode: SimMode| {
            m.watchdog_tripped = false;
            if !protected {
                m.mode = mode;
            }
        };
        Some(match *request {
            Request::ReadStatus1 => Reply::Status1(self.status1()),
            Request::ReadStatus2 => Reply::Status2(self.feedback()),
            Request::ReadStatus3 => Reply::Status3(self.status3()),
            Request::ReadEncoderPosition => Reply::EncoderPosition {
                pulses: sat_i32(self.encoder_raw() - self.encoder_offset),
            },
            Request::ReadEncoderRaw => Reply::EncoderRaw {
                pulses: sat_i32(self.encoder_raw()),
            },
            Request::ReadEncoderZeroOffset => Reply::EncoderZeroOffset {
                offset_pulses: sat_i32(self.encoder_offset),
            },
            Request::WriteEncoderZero { offset_pulses } => {
                self.rom_encoder_offset = i64::from(offset_pulses);
                Reply::EncoderZeroWritten { offset_pulses }
            }
            Request::WriteCurrentPositionAsZero => {
                let offset_pulses = sat_i32(self.encoder_raw());
                self.rom_encoder_offset = i64::from(offset_pulses);
                Reply::CurrentPositionAsZeroWritten { offset_pulses }
            }
            Request::SystemReset => {
                self.reset();
                return None;
            }
            Request::ReadCanId => Reply::CanId { id: self.spec.id },
            // Re-addressing is not simulated: the motor echoes the write and keeps its ID.
            Request::SetCanId { id } => Reply::CanIdSet { id },
            Request::ReadMultiTurnAngle => Reply::MultiTurnAngle {
                angle_centideg: (self.angle_deg * 100.0)
                    .round()
                    .clamp(f64::from(i32::MIN), f64::from(i32::MAX))
                    as i32,
            },
            Request::Torque { iq_centiamps } => {
                motion(
                    self,
                    SimMode::Torque {
                        iq_a: f64::from(iq_centiamps) / 100.0,
                    },
                );
                Reply::Torque(self.feedback())
            }
            Request::Speed { speed_centidps } => {
                motion(
                    self,
                    SimMode::Speed {
                        target_dps: f64::from(speed_centidps) / 100.0,
                    },
                );
                Reply::Speed(self.feedback())
            }
            Request::Position {
                max_speed_dps,
                angle_centideg,
            } => {
                motion(
                    self,
                    SimMode::Position {
                        target_deg: f64::from(angle_centideg) / 100.0,
                        max_speed_dps: f64::from(max_speed_dps),
                    },
                );
                Reply::Position(self.feedback())
            }
            Request::Shutdown => {
                self.mode = SimMode::Off;
                Reply::Shutdown
            }
            Request::Stop => {
                let here = self.angle_deg;
                motion(
                    self,
                    SimMode::Position {
                        target_deg: here,
                        max_speed_dps: self.spec.max_speed_dps,
                    },
                );
                Reply::Stop
            }
            Request::BrakeRelease => {
                self.brake_released = true;
                Reply::BrakeRelease
            }
            Request::BrakeLock => {
                if self.spec.has_brake {
                    self.brake_released = false;
                }
                Reply::BrakeLock
            }
            Request::SetCommWatchdog { timeout_ms } => {
                self.watchdog_ms = timeout_ms;
                self.watchdog_tripped = false;
                Reply::CommWatchdog { timeout_ms }
            }
            Request::ReadModel => Reply::Model(ModelName::from_text(&self.spec.model)),
            Request::ReadFirmwareDate => Reply::FirmwareDate(self.spec.firmware),
            Request::ReadPid(q) => match (self.spec.pid_layout, q) {
                // A V3 firmware ignores byte 1 and sends its six gains.
                (PidLayout::V3, _) => Reply::Pid(PidParam::V3(self.pid_v3)),
                (PidLayout::V4, PidQuery::V4(index)) => Reply::Pid(PidParam::V4 {
                    index,
                    value: self.pid_v4(index),
                }),
                // A V4 firmware has no index 0: it does not answer.
                (PidLayout::V4, PidQuery::V3All) => return None,
            },
            Request::WritePid { memory, param } => {
                let bytes = Request::WritePid { memory, param }.to_bytes();
                match self.spec.pid_layout {
                    PidLayout::V3 => {
                        // A V3 firmware takes bytes 2..8 as the six gains, whatever they are:
                        // a V4 frame would overwrite them with the bytes of a float.
                        self.pid_v3 = PidGainsV3 {
                            current_kp: bytes[2],
                            current_ki: bytes[3],
                            speed_kp: bytes[4],
                            speed_ki: bytes[5],
                            position_kp: bytes[6],
                            position_ki: bytes[7],
                        };
                        Reply::PidWritten {
                            memory,
                            param: PidParam::V3(self.pid_v3),
                        }
                    }
                    PidLayout::V4 => match param {
                        PidParam::V4 { index, value } => {
                            self.pid_v4[index as usize - 1] = value;
                            Reply::PidWritten { memory, param }
                        }
                        PidParam::V3(_) => return None,
                    },
                }
            }
        })
    }
}

fn sat_i8(v: f64) -> i8 {
    v.round().clamp(f64::from(i8::MIN), f64::from(i8::MAX)) as i8
}

fn sat_i16(v: f64) -> i16 {
    v.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn sat_i32(v: i64) -> i32 {
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motor() -> SimMotor {
        let mut m = SimMotor::new(
            SimMotorSpec::x6_40(MotorId::new(1).unwrap()),
            Duration::ZERO,
        );
        m.handle(Duration::ZERO, &Request::BrakeRelease);
        m
    }

    #[test]
    fn position_mode_reaches_the_target_at_the_speed_limit() {
        let mut m = motor();
        m.handle(Duration::ZERO, &Request::position(90.0, 180.0).unwrap());
        m.advance(Duration::from_millis(250));
        // Half way at 180 °/s after ~0.25 s (minus the speed loop's lag).
        assert!((35.0..47.0).contains(&m.angle_deg()), "{}", m.angle_deg());
        m.advance(Duration::from_secs(2));
        assert!((m.angle_deg() - 90.0).abs() < 0.05, "{}", m.angle_deg());
        assert!(m.speed_dps().abs() < 1.0);
    }

    #[test]
    fn moved_from_outside_it_keeps_its_protocol_and_reports_what_it_was_told() {
        let mut m = motor();
        m.set_external(true);
        m.handle(Duration::ZERO, &Request::position(90.0, 180.0).unwrap());
        m.set_measured(10.0, 20.0, 1.5, 40.0);
        // Its own model does not move it; in between measurements it goes on at their speed.
        m.advance(Duration::from_millis(100));
        assert!((m.angle_deg() - 12.0).abs() < 1e-9, "{}", m.angle_deg());
        assert_eq!(
            m.mode(),
            SimMode::Position {
                target_deg: 90.0,
                max_speed_dps: 180.0
            }
        );
        let Some(Reply::Status2(f)) = m.handle(Duration::from_millis(100), &Request::ReadStatus2)
        else {
            panic!("a status 2 reply")
        };
        assert_eq!(
            (f.angle_deg, f.speed_dps, f.iq_centiamps, f.temperature_c),
            (12, 20, 150, 40)
        );
        // Its protection still acts on what the outside model says.
        m.set_measured(12.0, 0.0, 0.0, 95.0);
        assert_eq!(m.mode(), SimMode::Off);
    }

    #[test]
    fn brake_blocks_motion_and_watchdog_stops_the_motor() {
        let mut m = SimMotor::new(
            SimMotorSpec::x6_40(MotorId::new(1).unwrap()),
            Duration::ZERO,
        );
        m.handle(Duration::ZERO, &Request::speed(100.0).unwrap());
        m.advance(Duration::from_millis(100));
        assert_eq!(m.angle_deg(), 0.0, "brake locked at power-on");
        m.handle(
            Duration::from_millis(100),
            &Request::SetCommWatchdog { timeout_ms: 50 },
        );
        m.handle(Duration::from_millis(100), &Request::BrakeRelease);
        m.advance(Duration::from_millis(140));
        assert!(m.angle_deg() > 1.0);
        m.advance(Duration::from_millis(300));
        assert!(m.watchdog_tripped());
        assert!(!m.brake_released());
        assert_eq!(m.mode(), SimMode::Off);
    }

    #[test]
    fn over_temperature_turns_the_output_off() {
        let mut m = motor();
        m.handle(Duration::ZERO, &Request::speed(100.0).unwrap());
        m.set_temperature_c(90.0);
        assert!(m.errors().contains(ErrorFlags::OVER_TEMPERATURE));
        assert_eq!(m.mode(), SimMode::Off);
        let r = m
            .handle(Duration::from_millis(1), &Request::ReadStatus1)
            .unwrap();
        let Reply::Status1(s) = r else { panic!() };
        assert_eq!(s.temperature_c, 90);
        assert!(s.errors.contains(ErrorFlags::OVER_TEMPERATURE));
    }

    #[test]
    fn a_v4_write_corrupts_a_v3_motor() {
        let mut m = motor();
        let w = Request::WritePid {
            memory: pbt_myactuator_protocol::PidMemory::Ram,
            param: PidParam::V4 {
                index: PidIndex::SpeedKp,
                value: 0.5,
            },
        };
        m.handle(Duration::ZERO, &w);
        assert_eq!(
            m.pid_v3().current_kp,
            0,
            "float bytes landed in the V3 gains"
        );
    }

    #[test]
    fn encoder_zero_written_to_rom_is_used_after_a_reset() {
        let mut m = motor();
        m.set_angle_deg(10.0);
        let ppd = m.spec().encoder_pulses_per_deg;
        let t = Duration::from_millis(1);
        let pos = |m: &mut SimMotor| match m.handle(t, &Request::ReadEncoderPosition) {
            Some(Reply::EncoderPosition { pulses }) => pulses,
            r => panic!("{r:?}"),
        };
        assert_eq!(pos(&mut m), (10.0 * ppd).round() as i32);
        let Some(Reply::CurrentPositionAsZeroWritten { offset_pulses }) =
            m.handle(t, &Request::WriteCurrentPositionAsZero)
        else {
            panic!()
        };
        assert_eq!(i64::from(offset_pulses), m.encoder_raw());
        // Not in use before the reset; the reset has no reply.
        assert_eq!(
            m.handle(t, &Request::ReadEncoderZeroOffset),
            Some(Reply::EncoderZeroOffset { offset_pulses: 0 })
        );
        assert_eq!(m.handle(t, &Request::SystemReset), None);
        assert_eq!(m.mode(), SimMode::Off);
        assert!(!m.brake_released());
        assert_eq!(pos(&mut m), 0);
        assert!(m.angle_deg().abs() < 1e-9, "{}", m.angle_deg());
        assert_eq!(
            m.handle(t, &Request::ReadEncoderRaw),
            Some(Reply::EncoderRaw {
                pulses: offset_pulses
            })
        );
    }

    #[test]
    fn status3_and_can_id() {
        let mut m = motor();
        m.handle(Duration::ZERO, &Request::torque(2.0).unwrap());
        let Some(Reply::Status3(s)) = m.handle(Duration::from_millis(1), &Request::ReadStatus3)
        else {
            panic!()
        };
        assert_eq!(s.phase_centiamps, [200, -100, -100]);
        let id = MotorId::new(1).unwrap();
        assert_eq!(
            m.handle(Duration::ZERO, &Request::ReadCanId),
            Some(Reply::CanId { id })
        );
        let five = MotorId::new(5).unwrap();
        assert_eq!(
            m.handle(Duration::ZERO, &Request::SetCanId { id: five }),
            Some(Reply::CanIdSet { id: five })
        );
        assert_eq!(m.spec().id, id, "re-addressing is not simulated");
    }
}
