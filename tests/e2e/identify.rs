//! Identification end to end: a world whose arm is not the config's (masses changed, a 0.8 kg
//! payload, more friction, sensor noise: `[launch] world_truth`) runs the excitation task
//! (`excite` step), the launch records its IPC, and `pbt identify` gets the world's gravity
//! and friction back from the recording; its overlay then drives the feed-forward.

use pbt_dynamics::Dynamics;
use pbt_test_support::{bin_dir, namespace, output_in_slot, root, shm_files, Launcher};
use std::process::Command;

/// The two-module arm with the identification task (copied beside it) and its scene by
/// absolute path.
fn arm_config(dir: &std::path::Path, extra_launch: &str) -> std::path::PathBuf {
    let configs = root().join("configs");
    std::fs::copy(
        configs.join("tasks/excitation_bb.toml"),
        dir.join("excitation_bb.toml"),
    )
    .unwrap();
    std::fs::copy(
        configs.join("tasks/identify_two_module.toml"),
        dir.join("identify.toml"),
    )
    .unwrap();
    let text = std::fs::read_to_string(configs.join("two_module_arm.toml"))
        .unwrap()
        .replace("\"scenes/", &format!("\"{}/scenes/", configs.display()))
        .replace(
            "task = \"tasks/two_module_demo.toml\"",
            &format!("task = \"identify.toml\"\n{extra_launch}"),
        );
    let path = dir.join("arm.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// What the world runs: unit 1 heavier (6 kg, another split), unit 2 lighter (1.8 kg), a
/// 0.8 kg payload, θ₁'s joint friction 0.8 (not 0.5), unit 2's motors' friction 0.3 (not
/// 0.2), and noise on every encoder, velocity and current.
const TRUTH_UNITS: &str = "units = [{ size = \"large\", mass = 6.0, mass_split = [0.45, 0.3, 0.25], driver = { plugin = \"sim\", config = { joint_friction_nm_s_per_rad = 0.8, noise = { position_rad = 1e-4, velocity_rad_s = 2e-3, current_a = 0.02 } } } }, { size = \"medium\", mass = 1.8, driver = { plugin = \"sim\", config = { motor = { friction_nm_s_per_rad = 0.3 }, noise = { position_rad = 1e-4, velocity_rad_s = 2e-3, current_a = 0.02 } } } }]\npayload = 0.8";

fn truth_config(dir: &std::path::Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("configs/two_module_arm.toml")).unwrap();
    let head = text.split("[launch]").next().unwrap();
    let text = head
        .replace(
            "units = [{ size = \"large\" }, { size = \"medium\" }]",
            TRUTH_UNITS,
        )
        .replace("scene = \"scenes/demo.toml\"", "");
    assert!(text.contains("payload = 0.8"), "{text}");
    let path = dir.join("truth.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_world_s_gravity_and_friction_come_back_from_a_recorded_excitation() {
    let ns = namespace("identify");
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let truth = truth_config(&dir);
    let cfg = arm_config(&dir, "world_truth = \"truth.toml\"");
    let mcap = dir.join("run.mcap");
    // Lockstep: the world is every process's clock, so each recorded state is stamped with the
    // simulated time of the step that measured it, however loaded the machine is.
    let mut l = Launcher::start_alone(
        cfg.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--lockstep",
            "--record-ipc",
            mcap.to_str().unwrap(),
        ],
    );
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 5/5 steps"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let overlay = dir.join("identified.toml");
    let o = output_in_slot(
        Command::new(bin_dir().join("pbt"))
            .arg("identify")
            .arg(&mcap)
            .arg("-c")
            .arg(&cfg)
            .args(["--modes", "BB", "--json", "-o"])
            .arg(&overlay),
    )
    .unwrap();
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&said).unwrap();
    assert!(v["samples"].as_u64().unwrap() > 10_000, "{said}");
    // The identified arm, as every process reads it: the config with the overlay.
    let modes = "BB".parse().unwrap();
    let cfg_text = std::fs::read_to_string(&cfg).unwrap().replace(
        "scene = ",
        &format!("identified = \"{}\"\nscene = ", overlay.display()),
    );
    let with_overlay = dir.join("arm_identified.toml");
    std::fs::write(&with_overlay, cfg_text).unwrap();
    let identified = pbt_model::load(&with_overlay).unwrap();
    let d_id = Dynamics::new(&identified, &modes).unwrap();
    assert!(d_id.is_identified());
    let d_truth = Dynamics::new(&pbt_model::load(&truth).unwrap(), &modes).unwrap();
    let d_model = Dynamics::new(&pbt_model::load(&cfg).unwrap(), &modes).unwrap();
    // Gravity (masses, first moments, the payload): within 2 % of the world's (of each θ
    // joint's largest holding torque over the excitation's range), where the config's model
    // is 20–80 % off.
    let qs = [
        [0.0, 0.6, 0.0, 0.8],
        [0.5, -0.9, 1.0, 0.4],
        [-1.0, 1.2, -0.5, -1.0],
        [2.0, 0.3, 0.3, 1.4],
        [0.0, 1.5, 0.0, -0.2],
    ];
    let g = |d: &Dynamics| -> Vec<Vec<f64>> {
        qs.iter().map(|q| d.gravity_torques(q).unwrap()).collect()
    };
    let (g_id, g_truth, g_model) = (g(&d_id), g(&d_truth), g(&d_model));
    for j in [1, 3] {
        let scale = g_truth.iter().map(|t| t[j].abs()).fold(0.0, f64::max);
        let off = |g: &[Vec<f64>]| -> f64 {
            g.iter()
                .zip(&g_truth)
                .map(|(a, b)| (a[j] - b[j]).abs())
                .fold(0.0, f64::max)
                / scale
        };
        let (id, model) = (off(&g_id), off(&g_model));
        eprintln!(
            "θ joint {j}: gravity off by {:.2} % (model {:.1} %) of {scale:.2} N·m",
            id * 100.0,
            model * 100.0
        );
        assert!(
            id < 0.02,
            "θ joint {j}: identified gravity off by {:.1} % of {scale:.2} N·m",
            id * 100.0
        );
        assert!(
            model > 0.15,
            "θ joint {j}: the model was only {:.1} % off",
            model * 100.0
        );
    }
    // Inertia (link inertias, masses and first moments in M(q), the rotors' armature on its
    // diagonal): the mass matrix within 2 % of the world's at every state, each entry against
    // √(M_ii M_jj). The hardest is φ₂'s inertia, 0.03 kg·m² of which the base rotor is 95 %:
    // the excitation's φ₂ torques are 0.5 N·m RMS, so its error is the noise's (every sample
    // stacked, its armature's σ is 1.5 %; every second sample, 2.2 %). The world's armature:
    // the base rotor's on φ, each bending rotor's times r_rev² on θ
    // (`pbt_world::MotorSettings::default().rotor_inertia_kgm2` each).
    let spec = pbt_model::load(&truth).unwrap();
    let rotor = pbt_world::MotorSettings::default().rotor_inertia_kgm2;
    let world_armature: Vec<f64> = spec
        .units
        .iter()
        .flat_map(|u| {
            [
                rotor,
                u.motors.bending.len() as f64 * u.r_rev * u.r_rev * rotor,
            ]
        })
        .collect();
    let mass = |d: &Dynamics, q: &[f64], armature: &[f64]| {
        let mut m = d.mass_matrix(q).unwrap();
        for (j, a) in armature.iter().enumerate() {
            m[(j, j)] += a;
        }
        m
    };
    let own = |d: &Dynamics| {
        d.joint_terms()
            .iter()
            .map(|t| t.armature)
            .collect::<Vec<_>>()
    };
    let (mut worst_id, mut worst_model) = (0.0f64, 0.0f64);
    let mut worst_at = String::new();
    for q in &qs {
        let m_truth = mass(&d_truth, q, &world_armature);
        let m_id = mass(&d_id, q, &own(&d_id));
        let m_model = mass(&d_model, q, &own(&d_model));
        for r in 0..4 {
            for c in 0..4 {
                let scale = (m_truth[(r, r)] * m_truth[(c, c)]).sqrt();
                let off = (m_id[(r, c)] - m_truth[(r, c)]).abs() / scale;
                if off > worst_id {
                    worst_id = off;
                    worst_at = format!(
                        "M[{r}][{c}] at q = {q:?}: {:.5} identified, {:.5} the world's",
                        m_id[(r, c)],
                        m_truth[(r, c)]
                    );
                }
                worst_model = worst_model.max((m_model[(r, c)] - m_truth[(r, c)]).abs() / scale);
            }
        }
    }
    eprintln!(
        "M(q): off by {:.2} % (model {:.1} %), the worst: {worst_at}",
        worst_id * 100.0,
        worst_model * 100.0,
    );
    assert!(
        worst_id < 0.02,
        "M(q) off by {:.2} %: {worst_at}",
        worst_id * 100.0
    );
    assert!(
        worst_model > 0.1,
        "the model's M(q) was only {worst_model} off"
    );
    // Viscous friction per joint (the world's motors and joints, through the transmissions):
    // φ: the base motor's; θ: the joint's and each bending motor's, times r_rev².
    let motors = [0.2, 0.3];
    let joint_friction = [0.8, 0.5];
    for (u, unit) in spec.units.iter().enumerate() {
        let n_bend = unit.motors.bending.len() as f64;
        let r = unit.r_rev;
        let want = [motors[u], joint_friction[u] + n_bend * r * r * motors[u]];
        for (k, w) in want.iter().enumerate() {
            let j = 2 * u + k;
            let got = d_id.joint_terms()[j].viscous;
            let name = format!("{}{}: viscous", ["φ", "θ"][k], u + 1);
            let sigma = v["base_parameters"]
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["name"] == name.as_str())
                .and_then(|p| p["std"].as_f64())
                .unwrap_or_else(|| panic!("no {name} in {said}"));
            eprintln!("{name}: {got:.4} ± {sigma:.4}, the world's {w:.4}");
            // Within 5 %. (Free-running, not lockstep, the world's states are stamped when a
            // driver read them, not when the world computed them: under load φ came out 9–17 %
            // and θ₂ 6–7 % off.)
            let tolerance = 0.05 * w;
            assert!(
                (got - w).abs() < tolerance,
                "{name}: {got} ± {sigma} vs the world's {w}"
            );
        }
    }
    // The overlay drives the feed-forward: the same excitation in the same world, run again
    // with it (lockstep, so both runs are exact, not a sample of the machine's timing), tracks
    // closer than the config's model did.
    let again = dir.join("excite_again.toml");
    let task_text = std::fs::read_to_string(dir.join("identify.toml")).unwrap();
    let upto_excite = task_text
        .split("[[step]]\nname = \"fold back")
        .next()
        .unwrap();
    std::fs::write(&again, upto_excite).unwrap();
    // The first launch lets go of its slot (launches run one at a time).
    drop(l);
    let mut l = Launcher::start_alone(
        with_overlay.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--lockstep",
            "--task",
            again.to_str().unwrap(),
        ],
    );
    let (code, out_id) = l.finish();
    assert_eq!(code, 0, "{out_id}");
    // (The excite step is two: to its start, then the excitation.)
    assert!(out_id.contains("task: 4/4 steps"), "{out_id}");
    // "task   4/5 done (max tracking error X mrad, RMS Y mrad)": (max, RMS) of the excitation.
    let excite_error = |out: &str, of: usize| -> (f64, f64) {
        let key = format!("task   4/{of} done (max tracking error ");
        let rest = out
            .lines()
            .find_map(|l| l.split(&key).nth(1))
            .unwrap_or_else(|| panic!("no `{key}` in {out}"));
        let number = |s: &str| -> f64 {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{rest}"))
        };
        let rms = rest.split("RMS ").nth(1).map(number);
        (
            number(rest),
            rms.unwrap_or_else(|| panic!("no RMS in {rest}")),
        )
    };
    let (model, identified) = (excite_error(&out, 5), excite_error(&out_id, 4));
    eprintln!(
        "tracking the excitation: max {} → {} mrad, RMS {} → {} mrad (model → identified)",
        model.0, identified.0, model.1, identified.1
    );
    assert!(
        identified.1 < 0.9 * model.1 && identified.0 < model.0,
        "tracking the excitation (max, RMS): {identified:?} mrad identified, {model:?} mrad with the model"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
