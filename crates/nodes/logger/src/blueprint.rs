//! The viewer layout sent with every recording: the arm in 3D with the events beside it, and one
//! tab per module (measured against commanded, rates, torques with limits, motors, mode lanes),
//! one for the whole arm and one for the processes' health.

use pbt_model::ArmSpec;
use rerun::blueprint::{
    Blueprint, ContainerLike, Grid, Horizontal, Spatial3DView, StateTimelineView, Tabs,
    TextLogView, TimeSeriesView, Vertical, VisualizableArchetype as _, VisualizerComponentMapping,
};

use crate::columns::record_component;
use crate::recorder::{
    motors_of, COMMAND_ARCHETYPE, DYNAMICS_ARCHETYPE, KINEMATICS_ARCHETYPE, STATE_ARCHETYPE,
};

/// One field of a full-rate record on a plot: entity, archetype, field, line names.
struct Line<'a> {
    entity: String,
    archetype: &'a str,
    field: String,
    names: Vec<String>,
}

/// A plot of record fields (each mapped onto `Scalars:scalars` of its entity) and of plain
/// `Scalars` entities.
fn record_series(name: &str, lines: &[Line<'_>], plain: &[String]) -> ContainerLike {
    let contents = lines
        .iter()
        .map(|l| l.entity.clone())
        .chain(plain.iter().cloned())
        .collect::<Vec<_>>();
    let mut view = TimeSeriesView::new(name).with_contents(contents);
    for l in lines {
        let visualizer = rerun::SeriesLines::new()
            .with_names(l.names.iter().map(String::as_str))
            .visualizer()
            .with_mappings([VisualizerComponentMapping::new_source_component(
                "Scalars:scalars",
                record_component(l.archetype, &l.field),
            )
            .into()]);
        view = view.with_overrides(l.entity.as_str(), [visualizer]);
    }
    view.into()
}

fn series(name: &str, contents: &[String]) -> ContainerLike {
    TimeSeriesView::new(name)
        .with_contents(contents.iter().cloned())
        .into()
}

fn lanes(name: &str, contents: &[String]) -> ContainerLike {
    StateTimelineView::new(name)
        .with_contents(contents.iter().cloned())
        .into()
}

fn module_tab(k: usize, spec: &ArmSpec) -> ContainerLike {
    let m = |leaf: &str| format!("/modules/{k}/{leaf}");
    let pair = |a: &str, b: &str| vec![a.to_string(), b.to_string()];
    let (phi, theta) = (format!("φ{k}"), format!("θ{k}"));
    let (motors, _) = motors_of(spec, k);
    let line = |entity: String, archetype, field: &str, names| Line {
        entity,
        archetype,
        field: field.to_string(),
        names,
    };
    Grid::new([
        record_series(
            &format!("module {k}: φ, θ measured and commanded [rad]"),
            &[
                line(m("state"), STATE_ARCHETYPE, "q", pair(&phi, &theta)),
                line(
                    m("cmd"),
                    COMMAND_ARCHETYPE,
                    "q",
                    pair(&format!("{phi} set"), &format!("{theta} set")),
                ),
            ],
            &[],
        ),
        record_series(
            &format!("module {k}: rates measured and commanded [rad/s]"),
            &[
                line(
                    m("state"),
                    STATE_ARCHETYPE,
                    "q_rate",
                    pair(&format!("dφ{k}/dt"), &format!("dθ{k}/dt")),
                ),
                line(
                    m("cmd"),
                    COMMAND_ARCHETYPE,
                    "q_rate",
                    pair(&format!("dφ{k}/dt set"), &format!("dθ{k}/dt set")),
                ),
            ],
            &[],
        ),
        record_series(
            &format!("module {k}: joint torques and feed-forward [N·m]"),
            &[
                line(
                    "/arm/dynamics".into(),
                    DYNAMICS_ARCHETYPE,
                    &format!("joint_torque_{k}"),
                    pair(&format!("τ{phi}"), &format!("τ{theta}")),
                ),
                line(
                    m("cmd"),
                    COMMAND_ARCHETYPE,
                    "torque_ff",
                    pair(&format!("τ{phi} ff"), &format!("τ{theta} ff")),
                ),
            ],
            &[],
        ),
        record_series(
            &format!("module {k}: motor torques and peak limits [N·m]"),
            &[line(
                "/arm/dynamics".into(),
                DYNAMICS_ARCHETYPE,
                &format!("motor_torque_{k}"),
                motors.clone(),
            )],
            &[m("motor_torque_limit")],
        ),
        record_series(
            &format!("module {k}: motor currents [A]"),
            &[line(m("state"), STATE_ARCHETYPE, "motor_current", motors)],
            &[],
        ),
        series(
            &format!("module {k}: motor temperatures [°C]"),
            &[m("motor_temperature")],
        ),
        series(
            &format!("module {k}: fault bits, restarts, missed samples"),
            &[m("fault_flags"), m("restarts"), m("missed")],
        ),
        lanes(
            &format!("module {k}: mode, clutch, control"),
            &[
                m("mode"),
                m("clutch"),
                m("cmd/control"),
                m("cmd/mode_request"),
            ],
        ),
    ])
    .with_grid_columns(2)
    .with_name(format!("module {k}"))
    .into()
}

/// The layout for an arm of `spec`'s units.
pub fn layout(spec: &ArmSpec) -> Blueprint {
    let n = spec.n_units();
    let mut tabs: Vec<ContainerLike> = (1..=n).map(|k| module_tab(k, spec)).collect();
    let modes: Vec<String> = (1..=n)
        .flat_map(|k| [format!("/modules/{k}/mode"), format!("/modules/{k}/clutch")])
        .collect();
    tabs.push(
        Grid::new([
            record_series(
                "end effector [m]",
                &[Line {
                    entity: "/arm/kinematics".into(),
                    archetype: KINEMATICS_ARCHETYPE,
                    field: "ee_position".into(),
                    names: vec!["x".into(), "y".into(), "z".into()],
                }],
                &[],
            ),
            record_series(
                "manipulability",
                &[Line {
                    entity: "/arm/kinematics".into(),
                    archetype: KINEMATICS_ARCHETYPE,
                    field: "manipulability".into(),
                    names: vec!["manipulability".into()],
                }],
                &[],
            ),
            record_series(
                "smallest motor torque margin (0 = at the peak torque)",
                &[Line {
                    entity: "/arm/dynamics".into(),
                    archetype: DYNAMICS_ARCHETYPE,
                    field: "min_torque_margin".into(),
                    names: vec!["min margin".into()],
                }],
                &[],
            ),
            lanes("modes and clutches", &modes),
        ])
        .with_grid_columns(2)
        .with_name("arm")
        .into(),
    );
    tabs.push(
        Grid::new([
            series("loop jitter [µs]", &["/health/jitter_us/**".into()]),
            series("cycle work [µs]", &["/health/exec_us/**".into()]),
            series(
                "missed cycles and overruns",
                &["/health/missed_cycles/**".into()],
            ),
            series("restarts", &["/health/restarts/**".into()]),
            series("cycle period [µs]", &["/health/period_us/**".into()]),
            lanes("process states", &["/health/state/**".into()]),
        ])
        .with_grid_columns(2)
        .with_name("processes")
        .into(),
    );
    tabs.push(
        Grid::new([
            series("samples", &["/logger/samples".into()]),
            series(
                "dropped (queue full) and missed upstream",
                &["/logger/dropped".into(), "/logger/missed_by_topic".into()],
            ),
            series("lag sample → writer [ms]", &["/logger/lag_ms".into()]),
            series("queue", &["/logger/queue".into()]),
        ])
        .with_grid_columns(2)
        .with_name("logger")
        .into(),
    );
    let left = Vertical::new([
        Spatial3DView::new("arm")
            .with_origin("/world")
            .with_contents(["/world/**"])
            .into(),
        TextLogView::new("events")
            .with_contents(["/events", "/logger/log"])
            .into(),
    ])
    .with_row_shares([0.7, 0.3]);
    Blueprint::new(
        Horizontal::new([left.into(), Tabs::new(tabs).into()]).with_column_shares([0.45, 0.55]),
    )
}
