//! The datagrams: little-endian, fixed layout, every one starting with `b"PW"`, the version,
//! the kind and the module number.
//!
//! | bytes | hello (kind 3) / command (kind 1) / state (kind 2) |
//! |---|---|
//! | 0..8 | `P W` version kind · module (u16) · motors (u8) · 0 |
//! | command | cycle (u64) · clutch request (u8) · 7 zero bytes · per motor: mode (u8), 7 zero bytes, position, velocity, torque, max velocity, max torque (f64 each) |
//! | state | step (u64) · simulated time ns (u64) · clutch (u8) · stopped (u8) · 2 zero bytes · fault bits (u32) · per motor: position, velocity, torque (f64), current, temperature (f32), fault bits (u32), enabled (u32) · text length (u8) · UTF-8 text |

use pbt_world::{ClutchRequest, ClutchState, MotorMode, Reading, Setpoint};

use crate::LinkError;

/// Wire version.
pub const VERSION: u8 = 1;
/// Motors at most per module.
pub const MAX_MOTORS: usize = 6;
/// Fault text at most `[bytes]`.
pub const MAX_TEXT: usize = 63;
/// The longest datagram `[bytes]`.
pub const MAX_DATAGRAM: usize = 8 + 24 + MAX_MOTORS * 40 + 1 + MAX_TEXT;

const KIND_COMMAND: u8 = 1;
const KIND_STATE: u8 = 2;
const KIND_HELLO: u8 = 3;

/// A sim plugin's setpoints for its module.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Command {
    /// Module number k, 1-based.
    pub module: u16,
    /// The driver host's cycle.
    pub cycle: u64,
    /// The clutch request.
    pub clutch: ClutchRequest,
    /// Setpoints, base first.
    pub setpoints: Vec<Setpoint>,
}

/// The world's measurement of a module after a step.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Module number k, 1-based.
    pub module: u16,
    /// World step count.
    pub step: u64,
    /// Simulated time `[ns]`.
    pub sim_time_ns: u64,
    /// The clutch.
    pub clutch: ClutchState,
    /// A contact stopped the arm.
    pub stopped: bool,
    /// Fault bits (motors' included).
    pub fault_flags: u32,
    /// Motors, base first.
    pub motors: Vec<Reading>,
    /// Text of the last fault.
    pub fault_text: String,
}

/// One datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Datagram {
    /// A plugin announces itself for module k; the world answers with states from then on.
    Hello {
        /// Module number.
        module: u16,
    },
    /// Setpoints.
    Command(Command),
    /// A measurement.
    State(State),
}

fn header(buf: &mut Vec<u8>, kind: u8, module: u16, n: usize) {
    buf.clear();
    buf.extend_from_slice(&[b'P', b'W', VERSION, kind]);
    buf.extend_from_slice(&module.to_le_bytes());
    buf.push(n.min(MAX_MOTORS) as u8);
    buf.push(0);
}

fn f64s(buf: &mut Vec<u8>, xs: &[f64]) {
    for x in xs {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

/// Encodes `d` into `buf` (cleared first); at most [`MAX_MOTORS`] motors and [`MAX_TEXT`]
/// bytes of text are kept.
pub fn encode(d: &Datagram, buf: &mut Vec<u8>) {
    match d {
        Datagram::Hello { module } => header(buf, KIND_HELLO, *module, 0),
        Datagram::Command(c) => encode_command(c, buf),
        Datagram::State(s) => encode_state(s, buf),
    }
}

/// [`encode`] of a command, without building a [`Datagram`].
pub fn encode_command(c: &Command, buf: &mut Vec<u8>) {
    header(buf, KIND_COMMAND, c.module, c.setpoints.len());
    buf.extend_from_slice(&c.cycle.to_le_bytes());
    buf.push(match c.clutch {
        ClutchRequest::Keep => 0,
        ClutchRequest::Release => 1,
        ClutchRequest::Engage => 2,
    });
    buf.extend_from_slice(&[0; 7]);
    for s in c.setpoints.iter().take(MAX_MOTORS) {
        buf.push(match s.mode {
            MotorMode::Off => 0,
            MotorMode::Position => 1,
            MotorMode::Velocity => 2,
            MotorMode::Torque => 3,
        });
        buf.extend_from_slice(&[0; 7]);
        f64s(
            buf,
            &[
                s.position_rad,
                s.velocity_rad_s,
                s.torque_nm,
                s.max_velocity_rad_s,
                s.max_torque_nm,
            ],
        );
    }
}

/// [`encode`] of a state, without building a [`Datagram`].
pub fn encode_state(s: &State, buf: &mut Vec<u8>) {
    header(buf, KIND_STATE, s.module, s.motors.len());
    buf.extend_from_slice(&s.step.to_le_bytes());
    buf.extend_from_slice(&s.sim_time_ns.to_le_bytes());
    buf.push(match s.clutch {
        ClutchState::Released => 0,
        ClutchState::Engaged => 1,
        ClutchState::Moving { engage: false, .. } => 2,
        ClutchState::Moving { engage: true, .. } => 3,
    });
    buf.push(u8::from(s.stopped));
    buf.extend_from_slice(&[0; 2]);
    buf.extend_from_slice(&s.fault_flags.to_le_bytes());
    for m in s.motors.iter().take(MAX_MOTORS) {
        f64s(buf, &[m.position_rad, m.velocity_rad_s, m.torque_nm]);
        buf.extend_from_slice(&(m.current_a as f32).to_le_bytes());
        buf.extend_from_slice(&(m.temperature_c as f32).to_le_bytes());
        buf.extend_from_slice(&m.fault_flags.to_le_bytes());
        buf.extend_from_slice(&u32::from(m.enabled).to_le_bytes());
    }
    let mut end = s.fault_text.len().min(MAX_TEXT);
    while !s.fault_text.is_char_boundary(end) {
        end -= 1;
    }
    buf.push(end as u8);
    buf.extend_from_slice(&s.fault_text.as_bytes()[..end]);
}

/// The state's fields after the header, into `out` (its motor list and text are reused, so a
/// warm `out` decodes without allocating).
fn read_state(r: &mut Reader<'_>, n: usize, out: &mut State) -> Result<(), LinkError> {
    out.step = r.u64()?;
    out.sim_time_ns = r.u64()?;
    out.clutch = match r.u8()? {
        0 => ClutchState::Released,
        1 => ClutchState::Engaged,
        2 => ClutchState::Moving {
            engage: false,
            left_s: 0.0,
        },
        3 => ClutchState::Moving {
            engage: true,
            left_s: 0.0,
        },
        _ => return Err(LinkError::Malformed("unknown clutch state")),
    };
    out.stopped = r.u8()? != 0;
    r.take(2)?;
    out.fault_flags = r.u32()?;
    out.motors.clear();
    for _ in 0..n {
        out.motors.push(Reading {
            position_rad: r.f64()?,
            velocity_rad_s: r.f64()?,
            torque_nm: r.f64()?,
            current_a: f64::from(r.f32()?),
            temperature_c: f64::from(r.f32()?),
            fault_flags: r.u32()?,
            enabled: r.u32()? != 0,
        });
    }
    let len = usize::from(r.u8()?);
    let text = std::str::from_utf8(r.take(len)?)
        .map_err(|_| LinkError::Malformed("fault text is not UTF-8"))?;
    out.fault_text.clear();
    out.fault_text.push_str(text);
    if r.at != r.b.len() {
        return Err(LinkError::Malformed("trailing bytes"));
    }
    Ok(())
}

/// Decodes a state datagram into `out` without allocating once `out` is warm; `Ok(false)` for
/// another kind of datagram (then `out` is unchanged).
pub fn decode_state_into(bytes: &[u8], out: &mut State) -> Result<bool, LinkError> {
    let mut r = Reader { b: bytes, at: 0 };
    let (kind, module, n) = read_header(&mut r)?;
    if kind != KIND_STATE {
        return Ok(false);
    }
    out.module = module;
    read_state(&mut r, n, out)?;
    Ok(true)
}

/// The common head of every datagram: magic, version, then (kind, module, motor count).
fn read_header(r: &mut Reader<'_>) -> Result<(u8, u16, usize), LinkError> {
    if r.take(2)? != b"PW" {
        return Err(LinkError::Malformed("not a world-link datagram"));
    }
    let version = r.u8()?;
    if version != VERSION {
        return Err(LinkError::Version {
            got: version,
            want: VERSION,
        });
    }
    let kind = r.u8()?;
    let module = u16::from_le_bytes(r.take(2)?.try_into().expect("2 bytes"));
    let n = usize::from(r.u8()?);
    r.u8()?;
    if n > MAX_MOTORS {
        return Err(LinkError::Malformed("more motors than a module has"));
    }
    Ok((kind, module, n))
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], LinkError> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or(LinkError::Malformed("datagram too short"))?;
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, LinkError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, LinkError> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn u64(&mut self) -> Result<u64, LinkError> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn f32(&mut self) -> Result<f32, LinkError> {
        Ok(f32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn f64(&mut self) -> Result<f64, LinkError> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
}

/// Decodes one datagram; refuses another version, an unknown kind, a short or long datagram.
pub fn decode(bytes: &[u8]) -> Result<Datagram, LinkError> {
    let mut r = Reader { b: bytes, at: 0 };
    let (kind, module, n) = read_header(&mut r)?;
    let d = match kind {
        KIND_HELLO => Datagram::Hello { module },
        KIND_COMMAND => {
            let cycle = r.u64()?;
            let clutch = match r.u8()? {
                0 => ClutchRequest::Keep,
                1 => ClutchRequest::Release,
                2 => ClutchRequest::Engage,
                _ => return Err(LinkError::Malformed("unknown clutch request")),
            };
            r.take(7)?;
            let mut setpoints = Vec::with_capacity(n);
            for _ in 0..n {
                let mode = match r.u8()? {
                    0 => MotorMode::Off,
                    1 => MotorMode::Position,
                    2 => MotorMode::Velocity,
                    3 => MotorMode::Torque,
                    _ => return Err(LinkError::Malformed("unknown motor mode")),
                };
                r.take(7)?;
                setpoints.push(Setpoint {
                    mode,
                    position_rad: r.f64()?,
                    velocity_rad_s: r.f64()?,
                    torque_nm: r.f64()?,
                    max_velocity_rad_s: r.f64()?,
                    max_torque_nm: r.f64()?,
                });
            }
            Datagram::Command(Command {
                module,
                cycle,
                clutch,
                setpoints,
            })
        }
        KIND_STATE => {
            let mut state = State {
                module,
                step: 0,
                sim_time_ns: 0,
                clutch: ClutchState::Released,
                stopped: false,
                fault_flags: 0,
                motors: Vec::with_capacity(n),
                fault_text: String::new(),
            };
            read_state(&mut r, n, &mut state)?;
            Datagram::State(state)
        }
        _ => return Err(LinkError::Malformed("unknown datagram kind")),
    };
    if r.at != bytes.len() {
        return Err(LinkError::Malformed("trailing bytes"));
    }
    Ok(d)
}
