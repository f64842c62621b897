//! The command-line options every pbt program shares to name an arm's IPC namespace.

use pbt_msgs::{NameError, Namespace};
use std::path::PathBuf;

/// `--namespace NAME` (env `PBT_NAMESPACE`): which arm's shared memory to join.
///
/// There is no built-in arm: the namespace comes from this option, the environment or the arm
/// config's `name`, in that order ([`NamespaceArgs::resolve`]).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct NamespaceArgs {
    /// IPC namespace of the arm (the `<arm>` in `pbt/<arm>/…`). By default the arm config's
    /// `name`, with `_` written as `-`.
    #[arg(long, env = "PBT_NAMESPACE")]
    pub namespace: Option<String>,
}

/// Why no namespace could be chosen.
#[derive(Debug, thiserror::Error)]
pub enum NamespaceArgError {
    /// Neither the option, the environment nor a config named the arm.
    #[error("which arm? give --namespace NAME, set PBT_NAMESPACE, or give the arm config (--config / PBT_CONFIG)")]
    Missing,
    /// The name cannot be a namespace.
    #[error(transparent)]
    Name(#[from] NameError),
}

impl NamespaceArgs {
    /// The namespace: `--namespace`/`PBT_NAMESPACE` if set, otherwise the arm config's name.
    /// Both go through [`Namespace::for_arm`], the one rule from a name to a namespace.
    pub fn resolve(&self, arm_name: Option<&str>) -> Result<Namespace, NamespaceArgError> {
        match self.namespace.as_deref().or(arm_name) {
            Some(name) => Ok(Namespace::for_arm(name)?),
            None => Err(NamespaceArgError::Missing),
        }
    }

    /// As [`NamespaceArgs::resolve`], reading the arm's name from `config` when one is given.
    pub fn resolve_with_config(
        &self,
        config: Option<&std::path::Path>,
    ) -> Result<Namespace, ArmArgsError> {
        if self.namespace.is_some() || config.is_none() {
            return Ok(self.resolve(None)?);
        }
        let spec = pbt_model::load(config.expect("checked above"))?;
        Ok(self.resolve(Some(&spec.name))?)
    }
}

/// The longest time any option of pbt takes (about 11.6 days): `Duration::from_secs_f64`
/// panics on larger or non-finite values, so every seconds option is parsed by [`seconds`].
pub const MAX_SECONDS: f64 = 1e6;

/// A clap value parser for seconds: a finite number in `[0, MAX_SECONDS]`.
pub fn seconds(text: &str) -> Result<std::time::Duration, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    checked_seconds(v)
}

/// `v` seconds as a duration, or why not (negative, not finite, above [`MAX_SECONDS`]).
pub fn checked_seconds(v: f64) -> Result<std::time::Duration, String> {
    if v.is_finite() && (0.0..=MAX_SECONDS).contains(&v) {
        Ok(std::time::Duration::from_secs_f64(v))
    } else {
        Err(format!(
            "{v} s: give a number of seconds from 0 to {MAX_SECONDS}"
        ))
    }
}

/// `--config FILE` plus [`NamespaceArgs`]: the command line of every process of an arm.
#[derive(Debug, Clone, clap::Args)]
pub struct ArmArgs {
    /// Arm config (TOML).
    #[arg(long, short = 'c', env = "PBT_CONFIG")]
    pub config: PathBuf,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub namespace: NamespaceArgs,
    /// Take part in a lockstep run (`pbt launch --lockstep`): run once per turn of the world
    /// process, on its simulated clock.
    #[arg(long)]
    pub lockstep: bool,
    /// How the process waits for its next sample: `event` (asleep on the samples' wake-up
    /// events), `spin` (polling, a whole core) or `hybrid[:µs]` (polling for a budget, 200 µs
    /// by default, then asleep). Only processes woken by samples (kinematics, dynamics) use it.
    #[arg(long, env = "PBT_WAIT", default_value = "event")]
    pub wait: crate::wait::WaitStrategy,
}

/// Why an arm's config or namespace could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ArmArgsError {
    /// The arm config is unreadable or invalid (the error names file, line and field).
    #[error(transparent)]
    Config(#[from] pbt_model::ConfigError),
    /// No usable namespace.
    #[error(transparent)]
    Namespace(#[from] NamespaceArgError),
}

impl ArmArgs {
    /// The arm and its namespace.
    pub fn load(&self) -> Result<(pbt_model::ArmSpec, Namespace), ArmArgsError> {
        let spec = pbt_model::load(&self.config)?;
        let ns = self.namespace.resolve(Some(&spec.name))?;
        Ok((spec, ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_refuse_what_would_panic() {
        assert_eq!(
            seconds("1.5").unwrap(),
            std::time::Duration::from_millis(1500)
        );
        for bad in ["inf", "nan", "-1", "1e300", "x"] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_option_wins_over_the_config_name_and_both_map_underscores() {
        let a = NamespaceArgs {
            namespace: Some("left_arm".into()),
        };
        assert_eq!(a.resolve(Some("other")).unwrap().arm(), "left-arm");
        let b = NamespaceArgs::default();
        assert_eq!(
            b.resolve(Some("two_module_arm")).unwrap().arm(),
            "two-module-arm"
        );
        assert!(matches!(b.resolve(None), Err(NamespaceArgError::Missing)));
    }
}
