//! How a process woken by samples ([`crate::arm::run_on_samples`]) waits for the next one: asleep
//! on the samples' wake-up events, polling them on a core, or polling for a while and then
//! asleep. Chosen per process in the arm config (`[launch] wait = { dynamics = "spin" }`), given
//! to the process as `--wait`.

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use crate::node::Node;
use crate::pubsub::Subscriber;

/// How a sample-woken loop waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitStrategy {
    /// Asleep on the wake-up events: no CPU while idle, one wake-up from idle per sample (tens
    /// of µs on a virtual machine, more when the host has given the idle CPU away).
    #[default]
    Event,
    /// Polls the inputs without sleeping: no wake-up latency, and a whole core — give the
    /// process a core of its own (`[launch] cpus`), or it takes the CPU its neighbours need.
    Spin,
    /// Polls for `spin` after each step, then sleeps on the events: a sample that comes within
    /// the budget is taken at once, for a CPU share of about `spin` × the sample rate.
    Hybrid {
        /// Polling budget after each step.
        spin: Duration,
    },
}

/// The default polling budget of `hybrid`.
pub const DEFAULT_HYBRID_SPIN: Duration = Duration::from_micros(200);

/// A wait strategy that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{text:?} is no wait strategy: give `event`, `spin`, `hybrid` or `hybrid:<µs>` (a budget of 1–100000 µs)")]
pub struct WaitStrategyError {
    text: String,
}

impl FromStr for WaitStrategy {
    type Err = WaitStrategyError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || WaitStrategyError {
            text: s.to_string(),
        };
        match s {
            "event" => Ok(Self::Event),
            "spin" => Ok(Self::Spin),
            "hybrid" => Ok(Self::Hybrid {
                spin: DEFAULT_HYBRID_SPIN,
            }),
            _ => {
                let us = s
                    .strip_prefix("hybrid:")
                    .map(|t| t.strip_suffix("us").unwrap_or(t))
                    .and_then(|t| t.parse::<u64>().ok())
                    .filter(|us| (1..=100_000).contains(us))
                    .ok_or_else(bad)?;
                Ok(Self::Hybrid {
                    spin: Duration::from_micros(us),
                })
            }
        }
    }
}

impl fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Event => f.write_str("event"),
            Self::Spin => f.write_str("spin"),
            Self::Hybrid { spin } => write!(f, "hybrid:{}", spin.as_micros()),
        }
    }
}

/// What polling found.
pub(crate) enum Polled {
    /// A trigger has a sample.
    Sample,
    /// The budget ran out first.
    Nothing,
    /// SIGINT/SIGTERM (or a requested shutdown).
    Stop,
}

/// Polls `triggers` until one has a sample, `budget` has passed, or the node is told to stop.
pub(crate) fn poll<T: pbt_msgs::Message>(
    node: &Node,
    triggers: &[Subscriber<T>],
    budget: Duration,
) -> Polled {
    let end = Instant::now() + budget;
    let mut n = 0u32;
    loop {
        if triggers.iter().any(|s| s.has_samples()) {
            return Polled::Sample;
        }
        n = n.wrapping_add(1);
        // The clock and the stop flag every 64 polls: a poll is a few atomic loads.
        if n % 64 == 0 {
            if node.stop_requested() {
                return Polled::Stop;
            }
            if Instant::now() >= end {
                return Polled::Nothing;
            }
        }
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strategies_read_and_print_back() {
        for (text, want) in [
            ("event", WaitStrategy::Event),
            ("spin", WaitStrategy::Spin),
            (
                "hybrid",
                WaitStrategy::Hybrid {
                    spin: DEFAULT_HYBRID_SPIN,
                },
            ),
            (
                "hybrid:50",
                WaitStrategy::Hybrid {
                    spin: Duration::from_micros(50),
                },
            ),
            (
                "hybrid:300us",
                WaitStrategy::Hybrid {
                    spin: Duration::from_micros(300),
                },
            ),
        ] {
            let got: WaitStrategy = text.parse().unwrap();
            assert_eq!(got, want, "{text}");
            assert_eq!(got.to_string().parse::<WaitStrategy>().unwrap(), want);
        }
        for bad in [
            "",
            "busy",
            "hybrid:",
            "hybrid:0",
            "hybrid:-3",
            "hybrid:1000000",
            "Spin",
        ] {
            let e = bad.parse::<WaitStrategy>().unwrap_err();
            assert!(e.to_string().contains("no wait strategy"), "{bad}: {e}");
        }
    }
}
