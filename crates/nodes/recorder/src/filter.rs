//! Which topics a recording or replay takes: shell globs on the topic name (`module/*/state`).

/// A set of include and exclude globs; a topic is taken when it matches an include (or there
/// are none) and no exclude.
#[derive(Debug, Clone, Default)]
pub struct TopicFilter {
    include: Vec<glob::Pattern>,
    exclude: Vec<glob::Pattern>,
}

/// A glob that does not parse.
#[derive(Debug, thiserror::Error)]
#[error("topic pattern {pattern:?}: {source}")]
pub struct TopicFilterError {
    /// The pattern.
    pub pattern: String,
    /// Why.
    pub source: glob::PatternError,
}

fn parse(patterns: &[String]) -> Result<Vec<glob::Pattern>, TopicFilterError> {
    patterns
        .iter()
        .map(|p| {
            glob::Pattern::new(p.trim_start_matches('/')).map_err(|source| TopicFilterError {
                pattern: p.clone(),
                source,
            })
        })
        .collect()
}

impl TopicFilter {
    /// Takes the topics matching one of `include` (all when empty) and none of `exclude`.
    pub fn new(include: &[String], exclude: &[String]) -> Result<Self, TopicFilterError> {
        Ok(Self {
            include: parse(include)?,
            exclude: parse(exclude)?,
        })
    }

    /// Whether `topic` (relative to the arm) is taken.
    pub fn takes(&self, topic: &str) -> bool {
        (self.include.is_empty() || self.include.iter().any(|p| p.matches(topic)))
            && !self.exclude.iter().any(|p| p.matches(topic))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs_include_and_exclude() {
        let all = TopicFilter::new(&[], &["heartbeat".into()]).unwrap();
        assert!(all.takes("module/1/state") && !all.takes("heartbeat"));
        let states =
            TopicFilter::new(&["module/*/state".into(), "/kinematics".into()], &[]).unwrap();
        assert!(states.takes("module/12/state") && states.takes("kinematics"));
        assert!(!states.takes("module/1/command") && !states.takes("dynamics"));
        let e = TopicFilter::new(&["module/[".into()], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"module/[\""), "{e}");
    }
}
