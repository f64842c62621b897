//! Every entity path the logger writes, in one place (the crate README has the table).

use pbt_kinematics::{FrameName, NamedFrame, SegmentKind};

/// Root of the 3D scene (z up).
pub const WORLD: &str = "world";
/// Root of the frame hierarchy: `world/arm/frames/u1/motor_top/mid/unit_end/u2/…/ee`
/// (host frames `host_1/…/host_6` in front when there is a host arm).
pub const FRAMES_ROOT: &str = "world/arm/frames";
/// The end effector's trail (a line strip in world coordinates).
pub const EE_TRAIL: &str = "world/arm/ee_trail";
/// The end-effector path of the newest planned trajectory.
pub const PLANNED_PATH: &str = "world/arm/planned_path";
/// The planned trajectory's mode switches (points labelled `unit 2 P→B`).
pub const PLANNED_SWITCHES: &str = "world/arm/planned_switches";
/// Events of every node as a text log.
pub const EVENTS: &str = "events";
/// The logger's own messages (gaps, drops, new publishers).
pub const LOGGER_LOG: &str = "logger/log";

/// Name of a frame in the hierarchy: `u<k>` for a unit's `unit_base`, `host_<k>`, `ee`, else
/// the frame's own name (`motor_top`, `mid`, `unit_end`).
pub fn frame_name(f: &NamedFrame) -> String {
    match f.name {
        FrameName::UnitBase => format!("u{}", f.unit),
        other => other.to_string(),
    }
}

/// The entity of one straight piece: `world/arm/links/u<k>/{motor,rod<n>,half_link<n>}`,
/// `world/arm/links/host/link<n>`, `world/arm/links/tool`.
pub fn link(unit: usize, kind: SegmentKind, n: usize) -> String {
    match kind {
        SegmentKind::Motor => format!("world/arm/links/u{unit}/motor"),
        SegmentKind::Rod => format!("world/arm/links/u{unit}/rod{n}"),
        SegmentKind::HalfLink => format!("world/arm/links/u{unit}/half_link{n}"),
        SegmentKind::HostLink => format!("world/arm/links/host/link{n}"),
        SegmentKind::Tool => "world/arm/links/tool".to_string(),
    }
}

/// `modules/<k>/<leaf>`: time series of module k (1-based).
pub fn module(k: usize, leaf: &str) -> String {
    format!("modules/{k}/{leaf}")
}

/// `arm/<leaf>`: whole-arm time series (kinematics, dynamics).
pub fn arm(leaf: &str) -> String {
    format!("arm/{leaf}")
}

/// `health/<metric>/<node>`: health of one process from its heartbeats, metric first so that
/// one plot shows a metric of every process (`health/jitter_us/**`). Characters other than
/// ASCII letters, digits, `-` and `_` in the node name become `_`.
pub fn node(name: &str, metric: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let clean = if clean.is_empty() {
        "unnamed".to_string()
    } else {
        clean
    };
    format!("health/{metric}/{clean}")
}

/// `logger/<leaf>`: the logger's own counters.
pub fn logger(leaf: &str) -> String {
    format!("logger/{leaf}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_paths() {
        assert_eq!(
            node("driver/1 x", "jitter_us"),
            "health/jitter_us/driver_1_x"
        );
        assert_eq!(node("", "state"), "health/state/unnamed");
        assert_eq!(link(2, SegmentKind::Rod, 3), "world/arm/links/u2/rod3");
        assert_eq!(module(1, "q"), "modules/1/q");
    }
}
