//! A task's `excite` step: read with its excitation file, it becomes a move to the start and
//! the excitation's quintic segments, which follow the Fourier series closely.

use pbt_identification::{ExcitationFile, Fourier};
use pbt_launcher::task::{excitation_segments, Task};
use pbt_model::ArmSpec;
use pbt_planning::JointQuintics;

fn excitation() -> ExcitationFile {
    let mut f = Fourier {
        period_s: 10.0,
        q0: vec![0.0, 0.6, 0.0, 0.5],
        a: vec![vec![0.0; 5]; 4],
        b: vec![vec![0.0; 5]; 4],
    };
    for j in 0..4 {
        for l in 1..5 {
            f.a[j][l] = 0.08 * ((j * 5 + l) as f64).sin();
            f.b[j][l] = 0.08 * ((j * 7 + l) as f64).cos();
        }
        f.a[j][0] = -f.a[j][1..].iter().sum::<f64>();
        f.b[j][0] = -(1..5).map(|l| (l + 1) as f64 * f.b[j][l]).sum::<f64>();
    }
    ExcitationFile {
        modes: "BB".into(),
        periods: 2,
        fourier: f,
    }
}

#[test]
fn the_segments_follow_the_fourier_series_and_start_and_end_at_rest() {
    let spec = ArmSpec::demo_two_units();
    let ex = excitation();
    let (start, segs) = excitation_segments(&ex, &spec).unwrap();
    assert_eq!(segs.len(), pbt_msgs::MAX_SEGMENTS);
    let total: f64 = segs.iter().map(|s| s.duration_ns as f64 * 1e-9).sum();
    assert!((total - 20.0).abs() < 1e-6, "{total}");
    assert_eq!(&segs[0].q_start[..4], &start[..]);
    assert!(segs[0].qd_start[..4].iter().all(|v| v.abs() < 1e-12));
    let last = segs.last().unwrap();
    for (j, s) in start.iter().enumerate() {
        assert!((last.q_end[j] - s).abs() < 1e-9);
        assert!(last.qd_end[j].abs() < 1e-9);
    }
    // Between the ends, the executor's quintic stays within 1 mrad of the series.
    let mut worst: f64 = 0.0;
    let mut t0 = 0.0;
    for s in &segs {
        let d = s.duration_ns as f64 * 1e-9;
        let q = JointQuintics::new(
            [&s.q_start[..4], &s.qd_start[..4], &s.qdd_start[..4]],
            [&s.q_end[..4], &s.qd_end[..4], &s.qdd_end[..4]],
            d,
        );
        for k in 0..=50 {
            let t = d * k as f64 / 50.0;
            let (a, _, _) = q.eval(t);
            let (b, _, _) = ex.fourier.eval(t0 + t);
            for j in 0..4 {
                worst = worst.max((a[j] - b[j]).abs());
            }
        }
        t0 += d;
    }
    assert!(worst < 1e-3, "the segments leave the series by {worst} rad");
}

#[test]
fn an_excite_step_becomes_a_move_to_its_start_and_the_excitation() {
    let dir = std::env::temp_dir().join(format!("pbt-excite-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("ex.toml"), toml::to_string(&excitation()).unwrap()).unwrap();
    std::fs::write(
        dir.join("task.toml"),
        "[[step]]\nname = \"shake\"\nexcite = \"ex.toml\"\n",
    )
    .unwrap();
    let spec = ArmSpec::demo_two_units();
    let task = Task::load(&dir.join("task.toml"), &spec).unwrap();
    assert_eq!(task.steps.len(), 2);
    assert_eq!(task.steps[0].name.as_deref(), Some("shake: to its start"));
    assert_eq!(task.steps[0].modes.as_deref(), Some("BB"));
    let (start, _) = excitation_segments(&excitation(), &spec).unwrap();
    assert_eq!(task.steps[0].joint.as_deref(), Some(&start[..]));
    assert_eq!(
        task.steps[1].play.as_ref().map(Vec::len),
        Some(pbt_msgs::MAX_SEGMENTS)
    );
    // A broken file is refused with its name and field.
    std::fs::write(dir.join("ex.toml"), "modes = \"BB\"\nperiods = 0\nperiod_s = 1.0\nq0 = [0.0, 0.0, 0.0, 0.0]\na = [[0.0, 0.0]]\nb = [[0.0, 0.0]]\n").unwrap();
    let err = Task::load(&dir.join("task.toml"), &spec)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ex.toml") && err.contains("field `a`"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
