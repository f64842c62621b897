//! Bus debugging for people bringing up real hardware: what frames mean, and frames to send.
//!
//! [`decode_lines`] reads frames in can-utils' formats, one per line:
//! - `candump -L` log lines: `(1700000000.123456) can0 141#A400F401A08C0000`
//! - `candump` screen lines: `can0  141   [8]  A4 00 F4 01 A0 8C 00 00` (optionally after a
//!   `(timestamp)`), and the same without the interface: `141 [8] A4 00 …`
//! - `cansend` frames: `141#A400F401A08C0000` (bytes may be separated by `.`)
//!
//! and prints per frame the command, the motor, the decoded fields with units and the error
//! flags by name, as text or as JSON lines. [`encode`] gives a request's frame in `cansend`
//! notation.
//!
//! ```
//! let mut out = Vec::new();
//! let input = "141#A400F401A08C0000\n241#9A320001E5010400\n";
//! pbt_plugin_myactuator_can::debug::decode_lines(input.as_bytes(), &mut out, false)?;
//! let text = String::from_utf8(out)?;
//! assert!(text.contains("request → motor 1: 0xA4 position: angle 360.00°, max speed 500 °/s"));
//! assert!(text.contains("errors 0x0004 [low voltage]"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use crate::protocol::{
    decode_raw, Address, DecodeError, Message, PidParam, PidQuery, Reply, Request,
};
use serde_json::{json, Map, Value};
use std::io::{BufRead, Write};

/// A frame read from a line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LineFrame {
    /// The `(…)` timestamp, as written.
    pub timestamp: Option<String>,
    /// The interface, e.g. `can0`.
    pub interface: Option<String>,
    /// The identifier.
    pub id: u32,
    /// Written as an extended (8-digit) identifier.
    pub extended: bool,
    /// The data bytes.
    pub data: Vec<u8>,
}

/// Why a line is not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot read {line:?} as a CAN frame: {reason}")]
pub struct LineError {
    /// The line.
    pub line: String,
    /// Why.
    pub reason: String,
}

fn hex_bytes(s: &str) -> Result<Vec<u8>, String> {
    let s: String = s.chars().filter(|c| *c != '.').collect();
    if let Some(c) = s.chars().find(|c| !c.is_ascii_hexdigit()) {
        return Err(format!("{c:?} is not a hex digit (in {s:?})"));
    }
    if s.len() % 2 != 0 {
        return Err(format!("odd number of hex digits in {s:?}"));
    }
    // ASCII only from here: byte offsets are character offsets.
    s.as_bytes()
        .chunks(2)
        .map(|p| {
            let hex = std::str::from_utf8(p).map_err(|e| e.to_string())?;
            u8::from_str_radix(hex, 16).map_err(|_| format!("{hex:?} is not a hex byte"))
        })
        .collect()
}

/// The ID and whether it is written as an extended one (8 digits, as can-utils do).
fn hex_id(s: &str) -> Result<(u32, bool), String> {
    if s.is_empty() || s.len() > 8 || !s.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(format!(
            "{s:?} is not a CAN ID (3 hex digits, or 8 for an extended ID)"
        ));
    }
    let id = u32::from_str_radix(s, 16).map_err(|_| format!("{s:?} is not a hex CAN ID"))?;
    Ok((id, s.len() > 3))
}

/// Reads one line in any of the accepted formats; `Ok(None)` for blank lines and `#` comments.
pub fn parse_line(line: &str) -> Result<Option<LineFrame>, LineError> {
    let fail = |reason: String| LineError {
        line: line.trim().to_string(),
        reason,
    };
    let t = line.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let mut tokens: Vec<&str> = t.split_whitespace().collect();
    let mut timestamp = None;
    if let Some(first) = tokens.first() {
        if first.starts_with('(') && first.ends_with(')') {
            timestamp = Some(first[1..first.len() - 1].to_string());
            tokens.remove(0);
        }
    }
    let (interface, id, data) = match tokens.as_slice() {
        [frame] if frame.contains('#') => (None, *frame, None),
        [iface, frame] if frame.contains('#') => (Some(*iface), *frame, None),
        [id, dlc, rest @ ..] if dlc.starts_with('[') => (None, *id, Some((*dlc, rest))),
        [iface, id, dlc, rest @ ..] if dlc.starts_with('[') => {
            (Some(*iface), *id, Some((*dlc, rest)))
        }
        _ => {
            return Err(fail(
                "expected `ID#DATA`, `IFACE ID#DATA` or `IFACE ID [LEN] BYTES…`".to_string(),
            ))
        }
    };
    let ((id, extended), data) = match data {
        None => {
            let (id, bytes) = id.split_once('#').unwrap_or((id, ""));
            if bytes.starts_with('#') {
                return Err(fail(
                    "CAN FD frames (`##`) are not MyActuator frames".to_string(),
                ));
            }
            if bytes.starts_with('R') || bytes.starts_with('r') {
                return Err(fail("remote frames carry no data".to_string()));
            }
            (hex_id(id).map_err(&fail)?, hex_bytes(bytes).map_err(&fail)?)
        }
        Some((dlc, rest)) => {
            let n: usize = dlc
                .trim_start_matches('[')
                .trim_end_matches(']')
                .parse()
                .map_err(|_| fail(format!("{dlc:?} is not a length like [8]")))?;
            if rest
                .first()
                .is_some_and(|r| r.eq_ignore_ascii_case("remote"))
            {
                return Err(fail("remote frames carry no data".to_string()));
            }
            let data = hex_bytes(&rest.concat()).map_err(&fail)?;
            if data.len() != n {
                return Err(fail(format!("length [{n}] but {} data bytes", data.len())));
            }
            (hex_id(id).map_err(&fail)?, data)
        }
    };
    if data.len() > 8 {
        return Err(fail(format!(
            "{} data bytes: a classic CAN frame carries at most 8",
            data.len()
        )));
    }
    Ok(Some(LineFrame {
        timestamp,
        interface: interface.map(str::to_string),
        id,
        extended,
        data,
    }))
}

/// One decoded field.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    /// JSON key, with the unit: `angle_deg`.
    pub key: &'static str,
    /// Its text for people: `angle 360.00°`.
    pub text: String,
    /// Its value for JSON.
    pub value: Value,
}

fn f(key: &'static str, text: String, value: Value) -> Field {
    Field { key, text, value }
}

fn pid_fields(p: &PidParam, out: &mut Vec<Field>) {
    match *p {
        PidParam::V3(g) => {
            out.push(f("layout", "layout v3".to_string(), json!("v3")));
            for (key, v) in [
                ("current_kp", g.current_kp),
                ("current_ki", g.current_ki),
                ("speed_kp", g.speed_kp),
                ("speed_ki", g.speed_ki),
                ("position_kp", g.position_kp),
                ("position_ki", g.position_ki),
            ] {
                out.push(f(key, format!("{key} {v}"), json!(v)));
            }
        }
        PidParam::V4 { index, value } => {
            out.push(f("layout", "layout v4".to_string(), json!("v4")));
            out.push(f("gain", index.name().to_string(), json!(index.name())));
            out.push(f(
                "value",
                format!("value {value}"),
                if value.is_finite() {
                    json!(value)
                } else {
                    json!(value.to_string())
                },
            ));
        }
    }
}

/// The fields of a message, with units.
pub fn fields(m: &Message) -> Vec<Field> {
    let mut out = Vec::new();
    match m {
        Message::Request { request, .. } => match *request {
            Request::Position {
                max_speed_dps,
                angle_centideg,
            } => {
                let deg = f64::from(angle_centideg) / 100.0;
                out.push(f("angle_deg", format!("angle {deg:.2}°"), json!(deg)));
                out.push(f(
                    "max_speed_dps",
                    format!("max speed {max_speed_dps} °/s"),
                    json!(max_speed_dps),
                ));
            }
            Request::Speed { speed_centidps } => {
                let v = f64::from(speed_centidps) / 100.0;
                out.push(f("speed_dps", format!("speed {v:.2} °/s"), json!(v)));
            }
            Request::Torque { iq_centiamps } => {
                let a = f64::from(iq_centiamps) / 100.0;
                out.push(f("iq_a", format!("current {a:.2} A"), json!(a)));
            }
            Request::SetCommWatchdog { timeout_ms } => out.push(f(
                "timeout_ms",
                if timeout_ms == 0 {
                    "timeout 0 ms (disabled)".to_string()
                } else {
                    format!("timeout {timeout_ms} ms")
                },
                json!(timeout_ms),
            )),
            Request::ReadPid(PidQuery::V3All) => out.push(f(
                "layout",
                "layout v3 (all gains)".to_string(),
                json!("v3"),
            )),
            Request::ReadPid(PidQuery::V4(i)) => {
                out.push(f("layout", "layout v4".to_string(), json!("v4")));
                out.push(f("gain", i.name().to_string(), json!(i.name())));
            }
            Request::WritePid { param, .. } => pid_fields(&param, &mut out),
            _ => {}
        },
        Message::Reply { reply, .. } => match reply {
            Reply::Status1(s) => {
                out.push(f(
                    "temperature_c",
                    format!("temperature {} °C", s.temperature_c),
                    json!(s.temperature_c),
                ));
                out.push(f(
                    "brake_released",
                    if s.brake_released {
                        "brake released"
                    } else {
                        "brake locked"
                    }
                    .to_string(),
                    json!(s.brake_released),
                ));
                out.push(f(
                    "voltage_v",
                    format!("voltage {:.1} V", s.voltage_v()),
                    json!(s.voltage_v()),
                ));
                out.push(f(
                    "errors",
                    format!("errors {}", s.errors),
                    json!(s.errors.0),
                ));
            }
            Reply::Status2(fb) | Reply::Torque(fb) | Reply::Speed(fb) | Reply::Position(fb) => {
                out.push(f(
                    "temperature_c",
                    format!("temperature {} °C", fb.temperature_c),
                    json!(fb.temperature_c),
                ));
                out.push(f(
                    "iq_a",
                    format!("current {:.2} A", fb.iq_a()),
                    json!(fb.iq_a()),
                ));
                out.push(f(
                    "speed_dps",
                    format!("speed {} °/s", fb.speed_dps),
                    json!(fb.speed_dps),
                ));
                out.push(f(
                    "angle_deg",
                    format!("angle {}°", fb.angle_deg),
                    json!(fb.angle_deg),
                ));
            }
            Reply::MultiTurnAngle { angle_centideg } => {
                let deg = f64::from(*angle_centideg) / 100.0;
                out.push(f("angle_deg", format!("angle {deg:.2}°"), json!(deg)));
            }
            Reply::CommWatchdog { timeout_ms } => out.push(f(
                "timeout_ms",
                if *timeout_ms == 0 {
                    "timeout 0 ms (disabled)".to_string()
                } else {
                    format!("timeout {timeout_ms} ms")
                },
                json!(timeout_ms),
            )),
            Reply::Model(m) => {
                out.push(f("model", format!("model {:?}", m.text()), json!(m.text())))
            }
            Reply::FirmwareDate(d) => out.push(f("firmware", format!("firmware {d}"), json!(d.0))),
            Reply::Pid(p) | Reply::PidWritten { param: p, .. } => pid_fields(p, &mut out),
            Reply::Shutdown | Reply::Stop | Reply::BrakeRelease | Reply::BrakeLock => {}
        },
    }
    out
}

/// One line of text for a message: `request → motor 1: 0xA4 position: angle 360.00°, …`.
pub fn describe(m: &Message) -> String {
    let head = match m {
        Message::Request { to, request } => format!("request → {to}: {}", request.command()),
        Message::Reply { from, reply } => format!("reply ← motor {from}: {}", reply.command()),
    };
    let fs = fields(m);
    if fs.is_empty() {
        head
    } else {
        format!(
            "{head}: {}",
            fs.iter()
                .map(|f| f.text.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// Counts of what [`decode_lines`] read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeSummary {
    /// Lines that were frames.
    pub frames: usize,
    /// Frames that are valid MyActuator messages.
    pub decoded: usize,
    /// Frames that are not (wrong length, unknown ID or command, undefined field).
    pub invalid: usize,
    /// Lines that were not frames.
    pub unreadable: usize,
}

fn frame_text(lf: &LineFrame) -> String {
    let mut s = String::new();
    if let Some(t) = &lf.timestamp {
        s.push_str(&format!("({t}) "));
    }
    if let Some(i) = &lf.interface {
        s.push_str(i);
        s.push(' ');
    }
    if lf.extended || lf.id > 0x7FF {
        s.push_str(&format!("{:08X} [{}]", lf.id, lf.data.len()));
    } else {
        s.push_str(&format!("{:03X} [{}]", lf.id, lf.data.len()));
    }
    for b in &lf.data {
        s.push_str(&format!(" {b:02X}"));
    }
    s
}

fn json_line(n: usize, lf: &LineFrame, r: &Result<Message, DecodeError>) -> Value {
    let mut o = Map::new();
    o.insert("line".into(), json!(n));
    if let Some(t) = &lf.timestamp {
        o.insert("timestamp".into(), json!(t));
    }
    if let Some(i) = &lf.interface {
        o.insert("interface".into(), json!(i));
    }
    o.insert("id".into(), json!(format!("{:#05x}", lf.id)));
    o.insert(
        "data".into(),
        json!(lf
            .data
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect::<String>()),
    );
    match r {
        Ok(m) => {
            let (dir, motor) = match m {
                Message::Request {
                    to: Address::Motor(id),
                    ..
                } => ("request", json!(id.get())),
                Message::Request {
                    to: Address::Broadcast,
                    ..
                } => ("request", json!("broadcast")),
                Message::Reply { from, .. } => ("reply", json!(from.get())),
            };
            o.insert("direction".into(), json!(dir));
            o.insert("motor".into(), motor);
            o.insert(
                "command".into(),
                json!(format!("{:#04X}", m.command().byte())),
            );
            o.insert("name".into(), json!(m.command().name()));
            let mut fm = Map::new();
            for fld in fields(m) {
                fm.insert(fld.key.into(), fld.value);
            }
            o.insert("fields".into(), Value::Object(fm));
            if let Message::Reply {
                reply: Reply::Status1(s),
                ..
            } = m
            {
                o.insert("error_flags".into(), json!(s.errors.names()));
            }
        }
        Err(e) => {
            o.insert("error".into(), json!(e.to_string()));
        }
    }
    Value::Object(o)
}

/// Reads frames line by line from `input` and writes what each means to `out`: one line of
/// text per frame, or with `json` one JSON object per line (JSON Lines). Lines that are not
/// frames and frames that are not MyActuator messages are reported and skipped.
pub fn decode_lines(
    input: impl BufRead,
    mut out: impl Write,
    json: bool,
) -> std::io::Result<DecodeSummary> {
    let mut sum = DecodeSummary::default();
    for (k, line) in input.lines().enumerate() {
        let line = line?;
        let n = k + 1;
        match parse_line(&line) {
            Ok(None) => {}
            Ok(Some(lf)) => {
                sum.frames += 1;
                let r = if lf.extended {
                    Err(DecodeError::ExtendedId { id: lf.id })
                } else {
                    decode_raw(lf.id, &lf.data)
                };
                match &r {
                    Ok(_) => sum.decoded += 1,
                    Err(_) => sum.invalid += 1,
                }
                if json {
                    writeln!(out, "{}", json_line(n, &lf, &r))?;
                } else {
                    match &r {
                        Ok(m) => writeln!(out, "{}  {}", frame_text(&lf), describe(m))?,
                        Err(e) => writeln!(out, "{}  invalid: {e}", frame_text(&lf))?,
                    }
                }
            }
            Err(e) => {
                sum.unreadable += 1;
                if json {
                    writeln!(out, "{}", json!({ "line": n, "error": e.to_string() }))?;
                } else {
                    writeln!(out, "line {n}: {e}")?;
                }
            }
        }
    }
    Ok(sum)
}

/// A request's frame in `cansend` notation, e.g. `141#A400F401A08C0000`.
pub fn encode(to: Address, request: &Request) -> String {
    request.encode(to).to_cansend()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::MotorId;

    fn text(input: &str) -> (String, DecodeSummary) {
        let mut out = Vec::new();
        let s = decode_lines(input.as_bytes(), &mut out, false).unwrap();
        (String::from_utf8(out).unwrap(), s)
    }

    #[test]
    fn the_three_formats() {
        let (t, s) = text(
            "(1700000000.123456) can0 141#A400F401A08C0000\n  can0  141   [8]  A4 00 F4 01 A0 8C 00 00\n141#A4.00.F4.01.A0.8C.00.00\n\n# comment\n",
        );
        assert_eq!(
            s,
            DecodeSummary {
                frames: 3,
                decoded: 3,
                invalid: 0,
                unreadable: 0
            }
        );
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines[0],
            "(1700000000.123456) can0 141 [8] A4 00 F4 01 A0 8C 00 00  request → motor 1: 0xA4 position: angle 360.00°, max speed 500 °/s"
        );
        assert!(lines[1].starts_with("can0 141 [8] A4"), "{}", lines[1]);
        assert!(lines[2].starts_with("141 [8] A4"), "{}", lines[2]);
    }

    #[test]
    fn replies_with_units_and_flags_by_name() {
        let (t, _) = text("241#A43264 00F4012D00\n241#9A320001E5011410\n241#920000 00A08C0000\n");
        // A space inside the data is not cansend; the first and third lines are refused.
        assert!(t.contains("line 1: cannot read"), "{t}");
        let (t, _) = text("241#A4326400F4012D00\n241#9A320001E5011410\n241#92000000A08C0000\n");
        let l: Vec<&str> = t.lines().collect();
        assert!(l[0].ends_with("reply ← motor 1: 0xA4 position: temperature 50 °C, current 1.00 A, speed 500 °/s, angle 45°"), "{}", l[0]);
        assert!(
            l[1].ends_with("errors 0x1014 [low voltage, over-current, over-temperature]"),
            "{}",
            l[1]
        );
        assert!(l[1].contains("brake released, voltage 48.5 V"), "{}", l[1]);
        assert!(
            l[2].ends_with("0x92 multi-turn angle: angle 360.00°"),
            "{}",
            l[2]
        );
    }

    #[test]
    fn invalid_frames_and_lines_are_reported() {
        let (t, s) = text("141#A400F4\n00000141#A400F401A08C0000\n7FF#0011223344556677\n141#R\nnot a frame\n141#A400F401A08C000011\n");
        assert_eq!(
            s,
            DecodeSummary {
                frames: 3,
                decoded: 0,
                invalid: 3,
                unreadable: 3
            }
        );
        assert!(
            t.contains("141 [3] A4 00 F4  invalid: 3 data bytes: MyActuator frames carry 8"),
            "{t}"
        );
        assert!(
            t.contains("00000141 [8]") && t.contains("extended ID"),
            "{t}"
        );
        assert!(
            t.contains("7FF [8]") && t.contains("is not a MyActuator request"),
            "{t}"
        );
        assert!(t.contains("remote frames carry no data"), "{t}");
        assert!(t.contains("at most 8"), "{t}");
    }

    /// Found by the fuzzer: multi-byte characters where hex digits belong.
    #[test]
    fn non_ascii_is_refused_not_a_panic() {
        let (t, s) = text("141#A4é0\n1é1#00\ncan0 141 [2] Aé 0\n(ü) can0 141#A400F401A08C0000\n");
        assert_eq!(s.unreadable, 3, "{t}");
        assert_eq!(s.decoded, 1, "{t}");
        assert!(t.contains("'é' is not a hex digit"), "{t}");
    }

    #[test]
    fn json_lines() {
        let mut out = Vec::new();
        decode_lines(
            "(1.5) can0 241#9A320001E5010400\nxyz\n".as_bytes(),
            &mut out,
            true,
        )
        .unwrap();
        let s = String::from_utf8(out).unwrap();
        let mut lines = s.lines();
        let v: Value = serde_json::from_str(lines.next().unwrap()).unwrap();
        assert_eq!(v["direction"], "reply");
        assert_eq!(v["motor"], 1);
        assert_eq!(v["command"], "0x9A");
        assert_eq!(v["timestamp"], "1.5");
        assert_eq!(v["fields"]["voltage_v"], 48.5);
        assert_eq!(v["fields"]["brake_released"], true);
        assert_eq!(v["error_flags"][0], "low voltage");
        let e: Value = serde_json::from_str(lines.next().unwrap()).unwrap();
        assert_eq!(e["line"], 2);
        assert!(e["error"].as_str().unwrap().contains("xyz"));
    }

    #[test]
    fn encode_position() {
        let r = Request::position(360.0, 500.0).unwrap();
        assert_eq!(
            encode(Address::Motor(MotorId::new(1).unwrap()), &r),
            "141#A400F401A08C0000"
        );
        assert_eq!(
            encode(Address::Broadcast, &Request::Stop),
            "280#8100000000000000"
        );
    }
}
