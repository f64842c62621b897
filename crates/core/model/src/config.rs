//! Reading an arm description from TOML, with errors that name file, line and field.

use crate::mode::{ModeString, MAX_UNITS};
use crate::motor::{MotorRef, MotorSpec, UnitMotors};
use crate::size::Size;
use crate::spec::{isometry_xyz_rpy, ArmSpec, DriverSpec, HostArm, UnitSpec};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::f64::consts::PI;
use std::fmt;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Why a config could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown field or a value of the wrong type.
    #[error("{}:{line}:{column}: {}{message}", path.display(), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The key at the error, when one can be named.
        field: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// Well-formed TOML describing an arm that cannot exist.
    #[error("{}{}: {}field `{field}`: {reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default(), unit.as_ref().map(|u| format!("{u}: ")).unwrap_or_default())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the table holding the field, when known.
        line: Option<usize>,
        /// The unit, e.g. `unit 2 (medium)`.
        unit: Option<UnitLabel>,
        /// The field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Names a unit in error messages: its 1-based index and size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnitLabel {
    /// 1-based index from the base.
    pub index: usize,
    /// Size preset name, if any.
    pub size: Option<&'static str>,
}

impl fmt::Display for UnitLabel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.size {
            Some(s) => write!(f, "unit {} ({s})", self.index),
            None => write!(f, "unit {}", self.index),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    name: Option<String>,
    #[serde(alias = "unit")]
    units: Spanned<Vec<Spanned<RawUnit>>>,
    tool_offset: Option<Spanned<f64>>,
    payload: Option<Spanned<f64>>,
    host: Option<Spanned<RawHost>>,
    modes: Option<Spanned<String>>,
    q0: Option<Spanned<Vec<f64>>>,
    driver: Option<RawDriver>,
    #[serde(default)]
    motor_specs: BTreeMap<String, MotorSpec>,
    #[serde(default)]
    launch: toml::Table,
    #[serde(default)]
    plugin_dirs: Vec<PathBuf>,
    scene: Option<String>,
    identified: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUnit {
    size: Option<Size>,
    l: Option<f64>,
    t: Option<f64>,
    mass: Option<f64>,
    mass_split: Option<[f64; 3]>,
    radius: Option<f64>,
    payload: Option<f64>,
    r_lin: Option<f64>,
    r_rev: Option<f64>,
    theta_max: Option<f64>,
    fold_max: Option<f64>,
    phi_min: Option<f64>,
    phi_max: Option<f64>,
    phi_cable_limit: Option<f64>,
    clutch_sensor: Option<bool>,
    phi_rate_max: Option<f64>,
    theta_rate_max: Option<f64>,
    motors: Option<RawMotors>,
    driver: Option<RawDriver>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotors {
    base: Option<RawMotorRef>,
    linear: Option<Vec<RawMotorRef>>,
    bending: Option<Vec<RawMotorRef>>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawMotorRef {
    model: Option<String>,
    bus: Option<String>,
    id: Option<u16>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawDriver {
    plugin: Option<String>,
    #[serde(default)]
    config: toml::Table,
    swaps: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHost {
    kind: String,
    d: Option<[f64; 6]>,
    a: Option<[f64; 6]>,
    alpha: Option<[f64; 6]>,
    masses: Option<[f64; 6]>,
    q_min: Option<[f64; 6]>,
    q_max: Option<[f64; 6]>,
    mount: Option<RawPose>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPose {
    #[serde(default)]
    xyz: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

/// Reads and validates an arm config file.
pub fn load(path: impl AsRef<Path>) -> Result<ArmSpec, ConfigError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

/// Parses and validates config text; `path` is only used in messages.
pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<ArmSpec, ConfigError> {
    let path = path.as_ref();
    let raw: RawArm = toml::from_str(text).map_err(|e| syntax_error(text, path, &e))?;
    Builder { text, path }.build(raw)
}

/// Deserializes config text into any serde type with the same located errors as [`parse`];
/// for sections other crates own (the launcher's `[launch]` table).
pub fn parse_as<T: serde::de::DeserializeOwned>(
    text: &str,
    path: impl AsRef<Path>,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| syntax_error(text, path.as_ref(), &e))
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

fn syntax_error(text: &str, path: &Path, e: &toml::de::Error) -> ConfigError {
    let start = e.span().map_or(0, |s| s.start);
    let (line, column) = line_col(text, start);
    let message = e.message().trim().to_string();
    let field = field_from_message(&message).or_else(|| key_before(text, start));
    ConfigError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        field,
        message,
    }
}

fn field_from_message(message: &str) -> Option<String> {
    let rest = message
        .strip_prefix("unknown field `")
        .or_else(|| message.strip_prefix("missing field `"))?;
    rest.split('`').next().map(str::to_string)
}

/// The key whose value starts at or contains `offset` (`key = value`), if any.
fn key_before(text: &str, offset: usize) -> Option<String> {
    let head = text.get(..offset.min(text.len()))?;
    let eq = head.rfind('=')?;
    let key_start = head[..eq].rfind(['\n', '{', ',']).map_or(0, |i| i + 1);
    let key = head[key_start..eq].trim();
    let ok = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '"'));
    ok.then(|| key.trim_matches('"').to_string())
}

struct Builder<'a> {
    text: &'a str,
    path: &'a Path,
}

impl Builder<'_> {
    fn invalid(
        &self,
        span: Option<std::ops::Range<usize>>,
        unit: Option<UnitLabel>,
        field: &str,
        reason: String,
    ) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_path_buf(),
            line: span.map(|s| line_col(self.text, s.start).0),
            unit,
            field: field.to_string(),
            reason,
        }
    }

    fn build(&self, raw: RawArm) -> Result<ArmSpec, ConfigError> {
        let units_span = raw.units.span();
        let raw_units = raw.units.into_inner();
        if raw_units.is_empty() || raw_units.len() > MAX_UNITS {
            return Err(self.invalid(
                Some(units_span),
                None,
                "units",
                format!(
                    "an arm has 1 to {MAX_UNITS} units, this one has {}",
                    raw_units.len()
                ),
            ));
        }
        let default_driver = raw.driver.clone();
        let mut spec = ArmSpec::from_units(raw.name.as_deref().unwrap_or("arm"), Vec::new());
        let base = self.path.parent().unwrap_or(Path::new("."));
        spec.plugin_dirs = raw.plugin_dirs.iter().map(|d| base.join(d)).collect();
        spec.scene = raw.scene.map(|s| scene_relative_to(&s, base));
        if let Some(file) = raw.identified {
            let path = crate::identified::identified_path(file.get_ref(), base);
            spec.identified = crate::identified::load_identified(&path).map_err(|e| match e {
                ConfigError::Io { source, .. } => self.invalid(
                    Some(file.span()),
                    None,
                    "identified",
                    format!("cannot read {}: {source}", path.display()),
                ),
                other => other,
            })?;
            spec.identified_source = Some(path);
        }
        for (name, mut m) in raw.motor_specs {
            m.name.clone_from(&name);
            for (field, v) in [
                ("gear_ratio", m.gear_ratio),
                ("rated_torque_nm", m.rated_torque_nm),
                ("peak_torque_nm", m.peak_torque_nm),
                ("rated_speed_rpm", m.rated_speed_rpm),
                ("voltage_v", m.voltage_v),
                ("torque_constant_nm_per_a", m.torque_constant_nm_per_a),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(self.invalid(
                        None,
                        None,
                        &format!("motor_specs.{name}.{field}"),
                        format!("must be a positive number, got {v}"),
                    ));
                }
            }
            spec.motor_specs.insert(name, m);
        }
        for (i, ru) in raw_units.into_iter().enumerate() {
            let span = ru.span();
            let unit = self.unit(i, span, ru.into_inner(), default_driver.as_ref(), &spec)?;
            spec.units.push(unit);
        }
        let n = spec.units.len();
        if let Some(name) = raw.name {
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(self.invalid(
                    None,
                    None,
                    "name",
                    format!(
                        "{name:?}: use letters, digits, '_' or '-' (it becomes an IPC namespace)"
                    ),
                ));
            }
        }
        if let Some(t) = raw.tool_offset {
            let v = *t.get_ref();
            if !v.is_finite() {
                return Err(self.invalid(
                    Some(t.span()),
                    None,
                    "tool_offset",
                    format!("must be finite, got {v}"),
                ));
            }
            spec.tool_offset = v;
        }
        if let Some(p) = raw.payload {
            let v = *p.get_ref();
            if !(v.is_finite() && v >= 0.0) {
                return Err(self.invalid(
                    Some(p.span()),
                    None,
                    "payload",
                    format!("must be ≥ 0 kg, got {v}"),
                ));
            }
            spec.payload = v;
        }
        if let Some(h) = raw.host {
            let span = h.span();
            spec.host = Some(self.host(span, h.into_inner())?);
        }
        spec.modes = match raw.modes {
            Some(m) => {
                let parsed: ModeString = m
                    .get_ref()
                    .parse()
                    .map_err(|e| self.invalid(Some(m.span()), None, "modes", format!("{e}")))?;
                if parsed.len() != n {
                    return Err(self.invalid(
                        Some(m.span()),
                        None,
                        "modes",
                        format!(
                            "{:?} has {} letters but the arm has {n} units",
                            m.get_ref(),
                            parsed.len()
                        ),
                    ));
                }
                parsed
            }
            None => ModeString::all(crate::Mode::Prismatic, n)
                .map_err(|e| self.invalid(None, None, "modes", e.to_string()))?,
        };
        let dof = spec.dof();
        spec.q0 = match raw.q0 {
            Some(q) => {
                let span = q.span();
                let q = q.into_inner();
                if q.len() != dof {
                    return Err(self.invalid(
                        Some(span),
                        None,
                        "q0",
                        format!("has {} values, the arm has {dof} joints", q.len()),
                    ));
                }
                let (lo, hi) = spec.joint_ranges(&spec.modes);
                for (j, v) in q.iter().enumerate() {
                    if !(v.is_finite() && *v >= lo[j] - 1e-12 && *v <= hi[j] + 1e-12) {
                        return Err(self.invalid(
                            Some(span),
                            None,
                            "q0",
                            format!(
                                "q0[{j}] = {v} is outside [{:.4}, {:.4}] for modes {}",
                                lo[j], hi[j], spec.modes
                            ),
                        ));
                    }
                }
                q
            }
            None => {
                let mut q = vec![0.0; dof];
                for (i, (u, m)) in spec.units.iter().zip(spec.modes.modes()).enumerate() {
                    q[spec.theta_index(i)] = match m {
                        crate::Mode::Prismatic => u.fold_max,
                        crate::Mode::Bending => 0.0,
                    };
                }
                q
            }
        };
        self.check_motor_ids(&spec, units_span)?;
        spec.launch = raw.launch;
        spec.source = Some(self.path.to_path_buf());
        Ok(spec)
    }

    fn unit(
        &self,
        i: usize,
        span: std::ops::Range<usize>,
        r: RawUnit,
        default_driver: Option<&RawDriver>,
        spec: &ArmSpec,
    ) -> Result<UnitSpec, ConfigError> {
        let label = UnitLabel {
            index: i + 1,
            size: r.size.map(Size::name),
        };
        let err = |field: &str, reason: String| {
            self.invalid(Some(span.clone()), Some(label.clone()), field, reason)
        };
        let mut u = match r.size {
            Some(s) => UnitSpec::from_size(s),
            None => {
                let missing: Vec<&str> = [
                    ("l", r.l),
                    ("t", r.t),
                    ("mass", r.mass),
                    ("radius", r.radius),
                ]
                .iter()
                .filter(|(_, v)| v.is_none())
                .map(|(k, _)| *k)
                .collect();
                if !missing.is_empty() {
                    return Err(err(
                        "size",
                        format!(
                            "give a size (large, medium, small) or all of l, t, mass, radius (missing: {})",
                            missing.join(", ")
                        ),
                    ));
                }
                let mut u = UnitSpec::from_size(Size::Medium);
                u.size = None;
                u
            }
        };
        macro_rules! set {
            ($field:ident, $check:expr, $what:expr) => {
                if let Some(v) = r.$field {
                    let check: fn(f64) -> bool = $check;
                    if !(v.is_finite() && check(v)) {
                        return Err(err(
                            stringify!($field),
                            format!("{} {}, got {v}", stringify!($field), $what),
                        ));
                    }
                    u.$field = v;
                }
            };
        }
        if let Some(v) = r.clutch_sensor {
            u.clutch_sensor = v;
        }
        set!(l, |v| v > 0.0, "must be a positive length [m]");
        set!(t, |v| v >= 0.0, "must be ≥ 0 [m]");
        set!(mass, |v| v >= 0.0, "must be ≥ 0 [kg]");
        set!(radius, |v| v > 0.0, "must be a positive radius [m]");
        set!(r_lin, |v| v > 0.0, "must be a positive reduction ratio");
        set!(r_rev, |v| v > 0.0, "must be a positive reduction ratio");
        set!(theta_max, |v| v > 0.0 && v <= PI, "must be in (0, π] rad");
        set!(fold_max, |v| v > 0.0 && v <= PI, "must be in (0, π] rad");
        set!(phi_min, |_| true, "must be finite");
        set!(phi_max, |_| true, "must be finite");
        set!(
            phi_cable_limit,
            |v| v > 0.0,
            "must be a positive angle [rad] (how far the cabling lets the base turn either way)"
        );
        set!(
            phi_rate_max,
            |v| v > 0.0,
            "must be a positive speed [rad/s]"
        );
        set!(
            theta_rate_max,
            |v| v > 0.0,
            "must be a positive speed [rad/s]"
        );
        if let Some(p) = r.payload {
            if !(p.is_finite() && p >= 0.0) {
                return Err(err("payload", format!("payload must be ≥ 0 [kg], got {p}")));
            }
            u.payload_rated = p;
        }
        if let Some(split) = r.mass_split {
            let sum: f64 = split.iter().sum();
            if split.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || (sum - 1.0).abs() > 1e-6 {
                return Err(err(
                    "mass_split",
                    format!("fractions [motor, lower, upper] must be ≥ 0 and sum to 1, got {split:?} (sum {sum})"),
                ));
            }
            u.mass_split = split;
        }
        if u.phi_min >= u.phi_max {
            return Err(err(
                "phi_min",
                format!(
                    "phi_min ({}) must be below phi_max ({})",
                    u.phi_min, u.phi_max
                ),
            ));
        }
        for (field, v) in [("phi_min", u.phi_min), ("phi_max", u.phi_max)] {
            if v.abs() > u.phi_cable_limit + 1e-12 {
                return Err(err(
                    field,
                    format!(
                        "{field} ({v} rad) is beyond what the cabling allows (±{} rad, \
                         phi_cable_limit)",
                        u.phi_cable_limit
                    ),
                ));
            }
        }
        if let Some(m) = r.motors {
            u.motors = merge_motors(&u.motors, m);
        }
        let known = |m: &MotorRef| spec.motor_specs.contains_key(&m.model);
        for (field, m) in std::iter::once(("motors.base", &u.motors.base))
            .chain(u.motors.linear.iter().map(|m| ("motors.linear", m)))
            .chain(u.motors.bending.iter().map(|m| ("motors.bending", m)))
        {
            if !known(m) {
                return Err(err(
                    field,
                    format!(
                        "unknown motor model {:?}; known: {} (add it under [motor_specs])",
                        m.model,
                        spec.motor_specs
                            .keys()
                            .cloned()
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        for (field, list) in [
            ("motors.linear", &u.motors.linear),
            ("motors.bending", &u.motors.bending),
        ] {
            if list.is_empty() || list.len() > 2 {
                return Err(err(
                    field,
                    format!("a drive has 1 or 2 motors, got {}", list.len()),
                ));
            }
        }
        let driver = r.driver.as_ref().or(default_driver);
        if let Some(d) = driver {
            u.driver = DriverSpec {
                plugin: d.plugin.clone().unwrap_or_else(|| "sim".to_string()),
                config: d.config.clone(),
                swaps: d.swaps,
            };
            if u.driver.plugin.is_empty() {
                return Err(err(
                    "driver.plugin",
                    "must name a plugin (e.g. \"sim\")".to_string(),
                ));
            }
        }
        Ok(u)
    }

    fn host(&self, span: std::ops::Range<usize>, h: RawHost) -> Result<HostArm, ConfigError> {
        if h.kind != "ur5" {
            return Err(self.invalid(
                Some(span),
                None,
                "host.kind",
                format!("unknown host arm {:?}; supported: \"ur5\"", h.kind),
            ));
        }
        let mut host = HostArm::ur5();
        let all = [
            h.d,
            h.a,
            h.alpha,
            h.masses,
            h.q_min,
            h.q_max,
            h.mount
                .as_ref()
                .map(|m| [m.xyz[0], m.xyz[1], m.xyz[2], m.rpy[0], m.rpy[1], m.rpy[2]]),
        ];
        if all.iter().flatten().flatten().any(|v| !v.is_finite()) {
            return Err(self.invalid(
                Some(span),
                None,
                "host",
                "every value must be finite".to_string(),
            ));
        }
        if let Some(v) = h.d {
            host.dh.d = v;
        }
        if let Some(v) = h.a {
            host.dh.a = v;
        }
        if let Some(v) = h.alpha {
            host.dh.alpha = v;
        }
        if let Some(v) = h.masses {
            if v.iter().any(|m| *m < 0.0) {
                return Err(self.invalid(
                    Some(span),
                    None,
                    "host.masses",
                    "masses must be ≥ 0 kg".to_string(),
                ));
            }
            host.masses = v;
        }
        if let Some(v) = h.q_min {
            host.q_min = v;
        }
        if let Some(v) = h.q_max {
            host.q_max = v;
        }
        if host.q_min.iter().zip(&host.q_max).any(|(a, b)| a >= b) {
            return Err(self.invalid(
                Some(span),
                None,
                "host.q_min",
                "every q_min must be below its q_max".to_string(),
            ));
        }
        if let Some(m) = h.mount {
            host.mount = isometry_xyz_rpy(m.xyz, m.rpy);
        }
        Ok(host)
    }

    fn check_motor_ids(
        &self,
        spec: &ArmSpec,
        span: std::ops::Range<usize>,
    ) -> Result<(), ConfigError> {
        let mut seen: HashMap<(String, u16), usize> = HashMap::new();
        for (i, u) in spec.units.iter().enumerate() {
            let motors = std::iter::once(&u.motors.base)
                .chain(&u.motors.linear)
                .chain(&u.motors.bending);
            for m in motors {
                if let (Some(bus), Some(id)) = (&m.bus, m.id) {
                    if let Some(first) = seen.insert((bus.clone(), id), i + 1) {
                        return Err(self.invalid(
                            Some(span.clone()),
                            Some(UnitLabel {
                                index: i + 1,
                                size: u.size.map(Size::name),
                            }),
                            "motors.id",
                            format!(
                                "ID {id} on bus {bus:?} is already used by a motor of unit {first}"
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

fn merge_motors(base: &UnitMotors, m: RawMotors) -> UnitMotors {
    let one = |preset: &MotorRef, r: &RawMotorRef| MotorRef {
        model: r.model.clone().unwrap_or_else(|| preset.model.clone()),
        bus: r.bus.clone().or_else(|| preset.bus.clone()),
        id: r.id.or(preset.id),
    };
    let list = |preset: &[MotorRef], r: Option<Vec<RawMotorRef>>| match r {
        None => preset.to_vec(),
        Some(rs) => rs
            .iter()
            .enumerate()
            .map(|(k, r)| one(preset.get(k).or(preset.first()).unwrap_or(&base.base), r))
            .collect(),
    };
    UnitMotors {
        base: m
            .base
            .as_ref()
            .map_or_else(|| base.base.clone(), |r| one(&base.base, r)),
        linear: list(&base.linear, m.linear),
        bending: list(&base.bending, m.bending),
    }
}

/// Whether a `scene` value names a file (a `/` or a `.toml` ending) rather than a reference
/// scene: the one rule every config, task file and command line follows.
pub fn names_scene_file(scene: &str) -> bool {
    scene.contains('/') || scene.ends_with(".toml")
}

/// A `scene` value as written in a file in `base`: a reference name unchanged, a file path
/// resolved against `base`.
pub fn scene_relative_to(scene: &str, base: &Path) -> String {
    if names_scene_file(scene) {
        base.join(scene).to_string_lossy().into_owned()
    } else {
        scene.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        parse(text, "arm.toml").unwrap_err().to_string()
    }

    #[test]
    fn one_line_per_unit() {
        let arm = parse(
            "units = [{ size = \"large\" }, { size = \"medium\" }]",
            "a.toml",
        )
        .unwrap();
        assert_eq!(arm.n_units(), 2);
        assert_eq!(arm.units[0].l, 0.16);
        assert_eq!(arm.units[1].l, 0.10);
        assert_eq!(arm.modes.to_string(), "PP");
        assert_eq!(arm.q0, vec![0.0, PI, 0.0, PI]);
        assert_eq!(arm.units[0].driver.plugin, "sim");
    }

    #[test]
    fn syntax_error_names_line_column_and_field() {
        let e = err("units = [{ size = \"large\" }]\ntool_offset = \"long\"\n");
        assert!(e.starts_with("arm.toml:2:15: field `tool_offset`"), "{e}");
        let e = err("units = [\n  { size = \"large\", lenght = 0.2 },\n]\n");
        assert!(e.starts_with("arm.toml:2:"), "{e}");
        assert!(e.contains("`lenght`"), "{e}");
        let e = err("units = [{ size = \"huge\" }]");
        assert!(e.contains("arm.toml:1:") && e.contains("size"), "{e}");
        let e = err("units = [ { size = \"large\" }");
        assert!(e.starts_with("arm.toml:1:"), "{e}");
    }

    #[test]
    fn semantic_errors_name_unit_and_field() {
        let e = err("units = [\n{ size = \"large\" },\n{ size = \"medium\", theta_max = 3.5 },\n]");
        assert!(
            e.starts_with("arm.toml:3: unit 2 (medium): field `theta_max`"),
            "{e}"
        );
        let e = err("units = [{ size = \"large\", l = -0.1 }]");
        assert!(e.contains("unit 1 (large): field `l`"), "{e}");
        let e = err("units = [{ size = \"large\" }]\nmodes = \"PB\"");
        assert!(e.contains("field `modes`") && e.contains("1 units"), "{e}");
        let e = err("units = [{ size = \"large\", l = nan }]");
        assert!(e.contains("field `l`"), "{e}");
        let e = err("units = []");
        assert!(e.contains("field `units`"), "{e}");
    }

    #[test]
    fn a_phi_range_beyond_the_cabling_is_refused() {
        let e = err("units = [{ size = \"large\", phi_max = 4.0 }]");
        assert!(
            e.contains("unit 1 (large): field `phi_max`") && e.contains("cabling"),
            "{e}"
        );
        let e = err("units = [{ size = \"large\", phi_min = -3.5, phi_cable_limit = 3.2 }]");
        assert!(e.contains("field `phi_min`"), "{e}");
        let ok = parse(
            "units = [{ size = \"large\", phi_max = 4.0, phi_cable_limit = 4.5 }]",
            "arm.toml",
        )
        .unwrap();
        assert_eq!(ok.units[0].phi_cable_limit, 4.5);
    }

    #[test]
    fn duplicate_can_ids_are_refused() {
        let text = r#"
units = [
  { size = "large", motors = { base = { bus = "can0", id = 1 } } },
  { size = "medium", motors = { base = { bus = "can0", id = 1 } } },
]"#;
        let e = err(text);
        assert!(
            e.contains("unit 2 (medium)") && e.contains("ID 1 on bus \"can0\""),
            "{e}"
        );
        // Same ID on another bus is fine.
        let ok = text.replacen("can0", "can1", 1);
        parse(&ok, "a.toml").unwrap();
    }

    #[test]
    fn driver_table_passes_through() {
        let arm = parse(
            "units = [{ size = \"large\", driver = { plugin = \"myactuator-can\", config = { interface = \"can0\", ids = [1, 2] } } }, { size = \"small\" }]\n[driver]\nplugin = \"sim\"\nconfig = { seed = 7 }\n",
            "a.toml",
        )
        .unwrap();
        assert_eq!(arm.units[0].driver.plugin, "myactuator-can");
        assert_eq!(
            arm.units[0].driver.config["interface"].as_str(),
            Some("can0")
        );
        assert_eq!(arm.units[1].driver.config["seed"].as_integer(), Some(7));
        assert!(arm.units[0]
            .driver
            .config_text()
            .contains("interface = \"can0\""));
    }

    #[test]
    fn host_arm_adds_six_joints() {
        let arm = parse(
            "units = [{ size = \"small\" }]\n[host]\nkind = \"ur5\"\n",
            "a.toml",
        )
        .unwrap();
        assert_eq!(arm.dof(), 8);
        assert_eq!(arm.phi_index(0), 6);
        let e = err("units = [{ size = \"small\" }]\n[host]\nkind = \"kuka\"\n");
        assert!(e.contains("host.kind"), "{e}");
    }

    #[test]
    fn swaps_default_off_for_hardware_drivers_and_plugin_dirs_follow_the_file() {
        let arm = parse(
            "plugin_dirs = [\"plugins\", \"/opt/pbt\"]\nunits = [{ size = \"large\", driver = { plugin = \"myactuator-can\" } }, { size = \"small\", driver = { plugin = \"myactuator-can\", swaps = true } }, { size = \"small\" }]\n",
            "/etc/arms/a.toml",
        )
        .unwrap();
        let d = |i: usize| &arm.units[i].driver;
        assert!(!d(0).swaps_allowed("myactuator-can"));
        assert!(d(1).swaps_allowed("myactuator-can"), "explicitly on");
        assert!(d(2).swaps_allowed("sim"));
        assert_eq!(
            arm.plugin_dirs,
            [
                std::path::PathBuf::from("/etc/arms/plugins"),
                std::path::PathBuf::from("/opt/pbt")
            ]
        );
        let e =
            err("units = [{ size = \"large\", driver = { plugin = \"sim\", swaps = \"yes\" } }]");
        assert!(e.contains("swaps") || e.contains("bool"), "{e}");
    }
}

#[cfg(test)]
mod identified_tests {
    use crate::{identified_text, load, IdentifiedSet};

    #[test]
    fn an_identified_overlay_is_read_relative_to_the_config_and_bad_ones_are_named() {
        let dir = std::env::temp_dir().join(format!("pbt-identified-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let set = IdentifiedSet {
            modes: "BB".parse().unwrap(),
            names: vec!["a".into(), "b".into()],
            parameters: vec![1.0, -2.5],
        };
        std::fs::write(
            dir.join("id.toml"),
            identified_text(std::slice::from_ref(&set), "test"),
        )
        .unwrap();
        let arm = |identified: &str| {
            std::fs::write(
                dir.join("arm.toml"),
                format!("units = [{{ size = \"large\" }}, {{ size = \"medium\" }}]\nidentified = \"{identified}\"\n"),
            )
            .unwrap();
            load(dir.join("arm.toml"))
        };
        let spec = arm("id.toml").unwrap();
        assert_eq!(spec.identified, vec![set]);
        assert_eq!(spec.identified_source, Some(dir.join("id.toml")));
        let err = arm("missing.toml").unwrap_err().to_string();
        assert!(
            err.contains("arm.toml:2")
                && err.contains("field `identified`")
                && err.contains("missing.toml"),
            "{err}"
        );
        std::fs::write(
            dir.join("id.toml"),
            "[[set]]\nmodes = \"BB\"\nnames = [\"a\"]\nparameters = [1.0, 2.0]\n",
        )
        .unwrap();
        let err = arm("id.toml").unwrap_err().to_string();
        assert!(
            err.contains("id.toml")
                && err.contains("set[0].parameters")
                && err.contains("2 values for 1 names"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
