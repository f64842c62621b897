//! The config as TOML holds it: serde types with their defaults, and TOML errors turned into
//! [`ConfigError`]s that name the field (`drives.linear.motors[1].direction`).
//!
//! Unknown keys are refused by `deny_unknown_fields`, except in `[pbt]`, which the driver host
//! owns (only `[pbt.module]`'s motors and reductions are read here). `drives` and `pid` are maps
//! by name, so that an unknown drive or gain is named with the list of known ones.

use super::{ConfigError, DriveKind, FaultAction};
use serde::Deserialize;
use std::collections::BTreeMap;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// Defaults of the fields that have one (see the module docs of [`super`]).
mod defaults {
    pub fn reply_timeout_ms() -> f64 {
        10.0
    }
    pub fn comm_watchdog_ms() -> f64 {
        100.0
    }
    pub fn pair_tolerance_deg() -> f64 {
        pbt_model::PAIR_TOLERANCE_RAD.to_degrees()
    }
    pub fn status_every() -> f64 {
        10.0
    }
    pub fn max_in_flight() -> f64 {
        2.0
    }
    pub fn max_temperature_c() -> f64 {
        80.0
    }
    pub fn speed_limit_dps() -> f64 {
        360.0
    }
    pub fn latency_ms() -> f64 {
        2.0
    }
    pub fn clutch_switch_ms() -> f64 {
        30.0
    }
    pub fn direction() -> f64 {
        1.0
    }
    pub fn yes() -> bool {
        true
    }
}

/// The whole table.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Config {
    pub interface: Option<String>,
    #[serde(default = "defaults::reply_timeout_ms")]
    pub reply_timeout_ms: f64,
    #[serde(default = "defaults::comm_watchdog_ms")]
    pub comm_watchdog_ms: f64,
    #[serde(default = "defaults::pair_tolerance_deg")]
    pub pair_tolerance_deg: f64,
    #[serde(default = "defaults::status_every")]
    pub status_every: f64,
    #[serde(default = "defaults::max_in_flight")]
    pub max_in_flight: f64,
    #[serde(default = "defaults::yes")]
    pub multi_turn_feedback: bool,
    #[serde(default = "defaults::max_temperature_c")]
    pub max_temperature_c: f64,
    #[serde(default = "defaults::speed_limit_dps")]
    pub speed_limit_dps: f64,
    #[serde(default)]
    pub pid_layout: PidLayoutName,
    #[serde(default)]
    pub fault_action: FaultAction,
    #[serde(default)]
    pub pid: BTreeMap<String, f64>,
    pub clutch: Option<Clutch>,
    #[serde(default)]
    pub sim: Sim,
    #[serde(default)]
    pub drives: BTreeMap<String, Drive>,
    pub pbt: Option<Pbt>,
}

/// `pid_layout`.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum PidLayoutName {
    #[default]
    Auto,
    V3,
    V4,
}

/// `[clutch]`: one table for every kind; fields of another kind are refused after reading.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Clutch {
    pub kind: Option<ClutchKind>,
    pub request_id: Option<i64>,
    pub channel: Option<i64>,
    pub on_releases: Option<bool>,
    pub value_path: Option<String>,
    pub active_low: Option<bool>,
    pub sense_channel: Option<i64>,
    pub sense_path: Option<String>,
    pub sense_active_low: Option<bool>,
}

/// `clutch.kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(super) enum ClutchKind {
    None,
    IoNode,
    Gpio,
}

/// `[sim]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Sim {
    #[serde(default = "defaults::latency_ms")]
    pub latency_ms: f64,
    #[serde(default = "defaults::clutch_switch_ms")]
    pub clutch_switch_ms: f64,
    #[serde(default)]
    pub world: super::SimWorld,
}

impl Default for Sim {
    fn default() -> Self {
        Sim {
            latency_ms: defaults::latency_ms(),
            clutch_switch_ms: defaults::clutch_switch_ms(),
            world: super::SimWorld::default(),
        }
    }
}

/// `[drives.<kind>]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Drive {
    pub gear_ratio: Option<f64>,
    pub motors: Option<Vec<Motor>>,
}

/// One entry of `drives.<kind>.motors`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Motor {
    pub id: Option<i64>,
    pub model: Option<String>,
    #[serde(default = "defaults::direction")]
    pub direction: f64,
    #[serde(default)]
    pub zero_offset_deg: f64,
    pub torque_constant_nm_per_a: Option<f64>,
    pub max_current_a: Option<f64>,
    #[serde(default = "defaults::yes")]
    pub has_brake: bool,
}

impl Default for Motor {
    /// A motor given only by `[pbt.module]`: every field at its default.
    fn default() -> Self {
        Motor {
            id: None,
            model: None,
            direction: defaults::direction(),
            zero_offset_deg: 0.0,
            torque_constant_nm_per_a: None,
            max_current_a: None,
            has_brake: defaults::yes(),
        }
    }
}

/// `[pbt]`, the driver host's table: only what this driver reads of it.
#[derive(Debug, Deserialize)]
pub(super) struct Pbt {
    pub module: Option<Module>,
}

/// `[pbt.module]`: the module as the arm config describes it.
#[derive(Debug, Deserialize)]
pub(super) struct Module {
    pub r_lin: Option<f64>,
    pub r_rev: Option<f64>,
    #[serde(default)]
    pub motors: Vec<ModuleMotor>,
}

/// One of `[pbt.module]`'s motors.
#[derive(Debug, Deserialize)]
pub(super) struct ModuleMotor {
    pub role: DriveKind,
    pub model: Option<String>,
    pub torque_constant_nm_per_a: Option<f64>,
    pub peak_torque_nm: Option<f64>,
    pub bus: Option<String>,
    pub id: Option<i64>,
}

/// Reads config text; TOML and type errors name the field.
pub(super) fn from_str(text: &str) -> Result<Config, ConfigError> {
    toml::from_str(text).map_err(|e| located(text, &e))
}

/// The error with the field it is about: the key or value at the error's position, plus the key
/// a "missing field" message names.
fn located(text: &str, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim();
    let mut field = e.span().and_then(|s| path_at(text, s.start));
    if let Some(name) = message
        .strip_prefix("missing field `")
        .and_then(|r| r.split('`').next())
    {
        field = Some(match field {
            Some(table) => format!("{table}.{name}"),
            None => name.to_string(),
        });
    }
    ConfigError {
        field: field.unwrap_or_else(|| "(toml)".to_string()),
        reason: reworded(message),
    }
}

/// serde's "invalid type: integer `5`, expected a string" as "must be a string, got integer `5`".
fn reworded(message: &str) -> String {
    let Some((got, expected)) = message
        .strip_prefix("invalid type: ")
        .and_then(|r| r.split_once(", expected "))
    else {
        return message.to_string();
    };
    let expected = match expected {
        "f64" | "f32" => "a number",
        "i64" | "i32" | "u64" | "u32" | "u16" | "u8" => "an integer",
        "a boolean" => "true or false",
        "a sequence" => "an array",
        "a map" => "a table",
        e if e.starts_with("struct ") => "a table",
        e => e,
    };
    format!("must be {expected}, got {got}")
}

/// The dotted path (`drives.linear.motors[1].id`) of the innermost key or value of `text` that
/// contains byte `offset`.
fn path_at(text: &str, offset: usize) -> Option<String> {
    let doc = DeTable::parse(text).ok()?;
    let mut best = None;
    walk_table(doc.get_ref(), "", offset, &mut best);
    best.map(|(_, path)| path)
}

/// Keeps in `best` the match with the shortest span: the innermost one.
fn keep(
    span: std::ops::Range<usize>,
    path: &str,
    offset: usize,
    best: &mut Option<(usize, String)>,
) {
    if span.contains(&offset) && best.as_ref().is_none_or(|(len, _)| span.len() <= *len) {
        *best = Some((span.len(), path.to_string()));
    }
}

fn walk_table(t: &DeTable<'_>, path: &str, offset: usize, best: &mut Option<(usize, String)>) {
    for (k, v) in t.iter() {
        let here = if path.is_empty() {
            k.get_ref().to_string()
        } else {
            format!("{path}.{}", k.get_ref())
        };
        keep(k.span(), &here, offset, best);
        walk_value(v, &here, offset, best);
    }
}

fn walk_value(
    v: &Spanned<DeValue<'_>>,
    path: &str,
    offset: usize,
    best: &mut Option<(usize, String)>,
) {
    keep(v.span(), path, offset, best);
    match v.get_ref() {
        DeValue::Table(t) => walk_table(t, path, offset, best),
        DeValue::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e, &format!("{path}[{i}]"), offset, best);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(text: &str) -> (String, String) {
        let e = from_str(text).unwrap_err();
        (e.field, e.reason)
    }

    #[test]
    fn errors_point_at_the_innermost_key() {
        let text = "[drives.linear]\nmotors = [{ id = 1 }, { id = 2, direction = \"x\" }]\n";
        assert_eq!(
            field(text),
            (
                "drives.linear.motors[1].direction".to_string(),
                "must be a number, got string \"x\"".to_string()
            )
        );
        let (f, r) = field("[clutch]\nkind = \"io-node\"\nrequest_id = 1.5\n");
        assert_eq!(f, "clutch.request_id");
        assert_eq!(r, "must be an integer, got floating point `1.5`");
        let (f, r) = field("[pbt.module]\nmotors = [{ model = \"X6-40\" }]\n");
        assert_eq!(f, "pbt.module.motors[0].role");
        assert_eq!(r, "missing field `role`");
        let (f, r) = field("interface = \n");
        assert_eq!(f, "(toml)");
        assert!(!r.is_empty());
        assert_eq!(field("drives = 3\n").1, "must be a table, got integer `3`");
    }
}
