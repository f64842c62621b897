//! The exported URDF is well-formed, and Pinocchio (an independent parser and FK) puts every
//! link where our FK puts the frame of the same name.

use pbt_kinematics::{urdf, Arm, FrameName};
use pbt_model::{ArmSpec, ModeString};

use pbt_test_support::{pinocchio::Pinocchio, root as workspace, TempDir};

fn link_name(unit: usize, name: FrameName) -> Option<String> {
    match name {
        FrameName::UnitBase => Some(format!("u{unit}_base")),
        FrameName::MotorTop => Some(format!("u{unit}_motor_top")),
        FrameName::Mid => Some(format!("u{unit}_mid")),
        FrameName::UnitEnd => Some(format!("u{unit}_end")),
        FrameName::EndEffector => Some("ee".into()),
        _ => None,
    }
}

fn check_against_pinocchio(tag: &str, arm: &Arm, cases: &[(&str, Vec<f64>)]) {
    let dir = TempDir::new("urdf-test");
    let mut requests = Vec::new();
    let mut expected = Vec::new();
    for (k, (m, q)) in cases.iter().enumerate() {
        let modes: ModeString = m.parse().unwrap();
        let text = urdf::export(arm, &modes, q).unwrap();
        let doc = roxmltree::Document::parse(&text).expect("URDF is well-formed XML");
        let links = doc.descendants().filter(|n| n.has_tag_name("link")).count();
        let joints = doc
            .descendants()
            .filter(|n| n.has_tag_name("joint"))
            .count();
        assert_eq!(links, joints + 1, "a tree has one link more than joints");
        let path = dir.join(format!("{tag}-{k}.urdf"));
        std::fs::write(&path, &text).unwrap();
        let q_urdf: Vec<f64> = urdf::joint_indices(arm, &modes)
            .iter()
            .map(|&i| q[i])
            .collect();
        let frames = arm.frames(q, &modes).unwrap();
        let named: Vec<(String, nalgebra::Matrix4<f64>)> = frames
            .iter()
            .filter_map(|f| link_name(f.unit, f.name).map(|n| (n, f.pose.matrix())))
            .collect();
        let names: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
        requests.push(serde_json::json!({"cmd": "fk", "urdf": path, "q": q_urdf, "frames": names}));
        expected.push((m.to_string(), named, urdf::joint_names(arm, &modes)));
    }
    let replies = Pinocchio::ask_all(&requests);
    assert_eq!(replies.len(), cases.len());
    for (reply, (m, named, joint_names)) in replies.iter().zip(expected) {
        assert!(reply.get("error").is_none(), "{m}: {reply}");
        let pin_joints: Vec<String> = serde_json::from_value(reply["joint_names"].clone()).unwrap();
        assert_eq!(pin_joints, joint_names, "{m}: joint order");
        for (name, ours) in named {
            let theirs = &reply["frames"][&name];
            for r in 0..4 {
                for c in 0..4 {
                    let v = theirs[r][c].as_f64().unwrap();
                    assert!(
                        (v - ours[(r, c)]).abs() < 1e-9,
                        "{m} {name}[{r}][{c}]: pinocchio {v} vs ours {}",
                        ours[(r, c)]
                    );
                }
            }
        }
    }
}

#[test]
fn two_unit_arm_matches_pinocchio_in_every_mode() {
    let mut spec = ArmSpec::demo_two_units();
    spec.tool_offset = 0.04;
    spec.payload = 1.5;
    let arm = Arm::new(&spec);
    check_against_pinocchio(
        "two",
        &arm,
        &[
            ("PP", vec![0.3, 1.1, -0.4, 2.0]),
            ("PB", vec![-1.2, 0.6, 0.8, -1.3]),
            ("BP", vec![2.5, 1.7, 0.2, 0.9]),
            ("BB", vec![0.7, -0.5, -2.9, 1.9]),
        ],
    );
}

#[test]
fn ur5_wrist_matches_pinocchio() {
    let text = std::fs::read_to_string(workspace().join("configs/pbt_wrist_ur5.toml")).unwrap();
    let spec = pbt_model::parse(&text, "pbt_wrist_ur5.toml").unwrap();
    let arm = Arm::new(&spec);
    let mut q = vec![0.4, -1.2, 1.5, -0.6, 1.1, 0.3, 0.5, 0.8];
    check_against_pinocchio("ur5b", &arm, &[("B", q.clone())]);
    q[7] = 1.4;
    check_against_pinocchio("ur5p", &arm, &[("P", q)]);
}
