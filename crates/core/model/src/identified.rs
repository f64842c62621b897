//! Identified dynamics (`pbt identify`'s overlay): for a mode string, the regressor's whole
//! parameter vector, which replaces the mass model's bodies in every dynamics built for it.

use crate::config::{parse_as, ConfigError};
use crate::mode::ModeString;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The identified parameters of one mode string: names and values in the regressor's layout
/// (`pbt_dynamics::Regressor::layout`), the joint terms last.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedSet {
    /// The mode string they hold for.
    pub modes: ModeString,
    /// Parameter names, checked against the arm's layout when applied.
    pub names: Vec<String>,
    /// Values.
    pub parameters: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOverlay {
    #[serde(default)]
    set: Vec<RawSet>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSet {
    modes: String,
    names: Vec<String>,
    parameters: Vec<f64>,
}

/// Reads an overlay file; errors name the file, the line and the field.
pub fn load_identified(path: &Path) -> Result<Vec<IdentifiedSet>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: RawOverlay = parse_as(&text, path)?;
    let invalid = |i: usize, field: &str, reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        line: None,
        unit: None,
        field: format!("set[{i}].{field}"),
        reason,
    };
    let mut out: Vec<IdentifiedSet> = Vec::new();
    for (i, s) in raw.set.into_iter().enumerate() {
        let modes: ModeString = s
            .modes
            .parse()
            .map_err(|e| invalid(i, "modes", format!("{e}")))?;
        if s.names.len() != s.parameters.len() {
            return Err(invalid(
                i,
                "parameters",
                format!("{} values for {} names", s.parameters.len(), s.names.len()),
            ));
        }
        if let Some(k) = s.parameters.iter().position(|v| !v.is_finite()) {
            return Err(invalid(i, "parameters", format!("value {k} is not finite")));
        }
        if out.iter().any(|o| o.modes == modes) {
            return Err(invalid(i, "modes", format!("{modes} appears twice")));
        }
        out.push(IdentifiedSet {
            modes,
            names: s.names,
            parameters: s.parameters,
        });
    }
    Ok(out)
}

/// The overlay file's text for `sets`, with a comment on top.
pub fn identified_text(sets: &[IdentifiedSet], comment: &str) -> String {
    let raw = RawOverlay {
        set: sets
            .iter()
            .map(|s| RawSet {
                modes: s.modes.to_string(),
                names: s.names.clone(),
                parameters: s.parameters.clone(),
            })
            .collect(),
    };
    let body = toml::to_string(&raw).unwrap_or_default();
    let head: String = comment.lines().map(|l| format!("# {l}\n")).collect();
    format!("{head}{body}")
}

/// `identified = "…"` as written in a config in `base`: relative paths are the config's.
pub(crate) fn identified_path(value: &str, base: &Path) -> PathBuf {
    base.join(value)
}
