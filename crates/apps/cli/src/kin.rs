//! `pbt fk | jacobian | ik | urdf | batch`.

use crate::args::{ArmArgs, IkArgs, JacobianArgs, Query};
use anyhow::{bail, Context, Result};
use pbt_collision::{ClearIkOptions, CollisionModel, ModelOptions};
use pbt_kinematics::{urdf as urdf_export, Arm, IkError, NumericIkOptions, Vector3};
use pbt_model::{ArmSpec, ModeString};
use serde_json::{json, Value};
use std::io::{BufRead, Write};
use std::process::ExitCode;

/// The arm of `--config`, or the paper's two-module arm.
pub fn load_arm(args: &ArmArgs) -> Result<ArmSpec> {
    match &args.config {
        Some(path) => Ok(pbt_model::load(path)?),
        None => Ok(ArmSpec::demo_two_units()),
    }
}

fn parse_modes(spec: &ArmSpec, modes: Option<&str>) -> Result<ModeString> {
    match modes {
        None => Ok(spec.modes),
        Some(m) => m.parse().with_context(|| format!("--modes {m:?}")),
    }
}

fn q_or_default(spec: &ArmSpec, q: Option<&[f64]>) -> Vec<f64> {
    q.map_or_else(|| spec.q0.clone(), <[f64]>::to_vec)
}

fn rows<const R: usize>(
    m: &nalgebra::OMatrix<f64, nalgebra::Const<R>, nalgebra::Dyn>,
) -> Vec<Vec<f64>> {
    (0..R).map(|r| m.row(r).iter().copied().collect()).collect()
}

fn fk_value(arm: &Arm, modes: &ModeString, q: &[f64]) -> Result<Value> {
    let frames = arm.frames(q, modes)?;
    let ee = frames.last().map(|f| f.pose.p).unwrap_or_default();
    let frames: Vec<Value> = frames
        .iter()
        .map(|f| {
            let m = f.pose.matrix();
            json!({
                "unit": f.unit,
                "name": f.name.to_string(),
                "matrix": (0..4).map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<f64>>()).collect::<Vec<_>>(),
            })
        })
        .collect();
    Ok(json!({"modes": modes.to_string(), "q": q, "ee": [ee.x, ee.y, ee.z], "frames": frames}))
}

fn jacobian_value(arm: &Arm, modes: &ModeString, q: &[f64], geometric: bool) -> Result<Value> {
    let j = arm.jacobian(q, modes)?;
    let w = arm.manipulability(q, modes)?;
    let mut v =
        json!({"modes": modes.to_string(), "q": q, "jacobian": rows(&j), "manipulability": w});
    if geometric {
        v["geometric"] = json!(rows(&arm.geometric_jacobian(q, modes)?));
    }
    Ok(v)
}

fn ik_value(
    arm: &Arm,
    modes: Option<&ModeString>,
    target: &[f64],
    free: Option<f64>,
    numeric: bool,
    seed: u64,
) -> Result<Value, IkError> {
    let opts = NumericIkOptions {
        seed,
        ..Default::default()
    };
    let t = Vector3::new(target[0], target[1], target[2]);
    let sols = match (numeric, modes) {
        (true, Some(m)) => vec![arm.ik_numeric(&t, m, &opts)?],
        (true, None) => arm.ik_any(&t, &opts)?,
        (false, m) => arm.ik(&t, m, free, &opts)?,
    };
    Ok(json!({
        "target": target,
        "solutions": sols.iter().map(|s| json!({
            "modes": s.modes.to_string(),
            "q": s.q,
            "residual_m": s.residual_m,
            "manipulability": s.manipulability,
        })).collect::<Vec<_>>(),
    }))
}

/// `pbt ik --scene`: collision-free solutions with their clearance, or why there are none
/// (the inner error). The outer error is a scene that cannot be read.
fn ik_clear_value(
    spec: &ArmSpec,
    scene: &str,
    modes: Option<&ModeString>,
    target: &[f64],
    seed: u64,
) -> Result<std::result::Result<Value, String>> {
    let scene = pbt_scene::resolve(scene).with_context(|| format!("--scene {scene}"))?;
    let model = CollisionModel::new(spec, &scene, ModelOptions::for_scene(&scene))
        .with_context(|| format!("scene `{}`", scene.name))?;
    // The scene's nominal poses (the cavity's UR5 poses) are the numeric solver's first starts.
    let options = ClearIkOptions {
        numeric: NumericIkOptions {
            seed,
            ..Default::default()
        },
        initial_guesses: scene.nominals.iter().map(|n| n.q.clone()).collect(),
        ..Default::default()
    };
    let t = Vector3::new(target[0], target[1], target[2]);
    let sols = match model.ik_clear(&t, modes, &options) {
        Ok(s) => s,
        Err(e) => return Ok(Err(format!("in scene `{}`: {e}", scene.name))),
    };
    Ok(Ok(json!({
        "target": target,
        "scene": scene.name,
        "solutions": sols.iter().map(|s| json!({
            "modes": s.solution.modes.to_string(),
            "q": s.solution.q,
            "residual_m": s.solution.residual_m,
            "manipulability": s.solution.manipulability,
            "clearance": s.clearance.map(|c| c.distance),
            "gaps": s.gaps.iter().map(|g| if g.is_finite() { json!(g) } else { Value::Null }).collect::<Vec<_>>(),
            "nearest": s.clearance.map(|c| json!({
                "object": model.object_name(c.object),
                "piece": c.piece.to_string(),
            })),
        })).collect::<Vec<_>>(),
    })))
}

fn ik_modes(spec: &ArmSpec, modes: Option<&str>) -> Result<Option<ModeString>> {
    match modes {
        Some(m) if m.eq_ignore_ascii_case("any") => Ok(None),
        other => parse_modes(spec, other).map(Some),
    }
}

fn print_json(v: &Value) -> Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer(&mut out, v)?;
    writeln!(out)?;
    Ok(())
}

pub fn fk(a: &Query) -> Result<ExitCode> {
    let spec = load_arm(&a.arm)?;
    let arm = Arm::new(&spec);
    let modes = parse_modes(&spec, a.modes.as_deref())?;
    let q = q_or_default(&spec, a.q.as_deref());
    let v = fk_value(&arm, &modes, &q)?;
    if a.json {
        print_json(&v)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "arm {}  modes {}  q = {}",
        spec.name,
        modes,
        fmt_vec(&q)
    )?;
    writeln!(
        out,
        "{:<5} {:<10} {:>10} {:>10} {:>10}   z axis",
        "unit", "frame", "x [m]", "y [m]", "z [m]"
    )?;
    for f in arm.frames(&q, &modes)? {
        let z = f.pose.z();
        let unit = if f.unit == 0 {
            "-".to_string()
        } else {
            f.unit.to_string()
        };
        writeln!(
            out,
            "{unit:<5} {:<10} {:>10.5} {:>10.5} {:>10.5}   ({:+.3}, {:+.3}, {:+.3})",
            f.name.to_string(),
            f.pose.p.x,
            f.pose.p.y,
            f.pose.p.z,
            z.x,
            z.y,
            z.z
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

pub fn jacobian(a: &JacobianArgs) -> Result<ExitCode> {
    let spec = load_arm(&a.query.arm)?;
    let arm = Arm::new(&spec);
    let modes = parse_modes(&spec, a.query.modes.as_deref())?;
    let q = q_or_default(&spec, a.query.q.as_deref());
    let v = jacobian_value(&arm, &modes, &q, a.geometric)?;
    if a.query.json {
        print_json(&v)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "arm {}  modes {}  q = {}",
        spec.name,
        modes,
        fmt_vec(&q)
    )?;
    let names = arm.joint_names();
    write!(out, "     ")?;
    for n in &names {
        write!(out, "{n:>10}")?;
    }
    writeln!(out)?;
    let j = arm.jacobian(&q, &modes)?;
    for (r, axis) in ["x", "y", "z"].iter().enumerate() {
        write!(out, "  {axis}  ")?;
        for c in 0..j.ncols() {
            write!(out, "{:>10.5}", j[(r, c)])?;
        }
        writeln!(out)?;
    }
    if a.geometric {
        let g = arm.geometric_jacobian(&q, &modes)?;
        for (r, axis) in ["ωx", "ωy", "ωz"].iter().enumerate() {
            write!(out, "  {axis} ")?;
            for c in 0..g.ncols() {
                write!(out, "{:>10.5}", g[(r + 3, c)])?;
            }
            writeln!(out)?;
        }
    }
    writeln!(
        out,
        "manipulability w = sqrt(det(J Jᵀ)) = {:.6e}",
        v["manipulability"].as_f64().unwrap_or(0.0)
    )?;
    Ok(ExitCode::SUCCESS)
}

pub fn ik(a: &IkArgs) -> Result<ExitCode> {
    let spec = load_arm(&a.arm)?;
    let arm = Arm::new(&spec);
    if a.target.len() != 3 {
        bail!("--target takes x,y,z (3 values), got {}", a.target.len());
    }
    let modes = ik_modes(&spec, a.modes.as_deref())?;
    let value = match &a.scene {
        Some(scene) => ik_clear_value(&spec, scene, modes.as_ref(), &a.target, a.seed)?,
        None => ik_value(&arm, modes.as_ref(), &a.target, a.free, a.numeric, a.seed)
            .map_err(|e| e.to_string()),
    };
    let v = match value {
        Ok(v) => v,
        Err(e) => {
            if a.json {
                print_json(&json!({"target": a.target, "solutions": [], "error": e.to_string()}))?;
            } else {
                eprintln!("pbt: unreachable: {e}");
            }
            return Ok(ExitCode::from(1));
        }
    };
    if a.json {
        print_json(&v)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = std::io::stdout().lock();
    let sols = v["solutions"].as_array().map_or(&[][..], Vec::as_slice);
    let order = if a.scene.is_some() {
        "collision-free, farthest from the obstacles first"
    } else {
        "best manipulability first"
    };
    writeln!(
        out,
        "target {}  {} solution(s), {order}",
        fmt_vec(&a.target),
        sols.len()
    )?;
    write!(out, "{:<6}", "modes")?;
    for n in arm.joint_names() {
        write!(out, "{n:>10}")?;
    }
    write!(out, "{:>12} {:>12}", "residual", "w")?;
    if a.scene.is_some() {
        write!(out, " {:>10}  nearest", "clearance")?;
    }
    writeln!(out)?;
    for s in sols {
        write!(out, "{:<6}", s["modes"].as_str().unwrap_or(""))?;
        for q in s["q"].as_array().into_iter().flatten() {
            write!(out, "{:>10.5}", q.as_f64().unwrap_or(f64::NAN))?;
        }
        write!(
            out,
            "{:>12.2e} {:>12.4e}",
            s["residual_m"].as_f64().unwrap_or(f64::NAN),
            s["manipulability"].as_f64().unwrap_or(f64::NAN)
        )?;
        if a.scene.is_some() {
            match s["clearance"].as_f64() {
                Some(c) => write!(
                    out,
                    " {c:>10.4}  {} – {}",
                    s["nearest"]["piece"].as_str().unwrap_or("?"),
                    s["nearest"]["object"].as_str().unwrap_or("?")
                )?,
                None => write!(out, " {:>10}  (no obstacles)", "-")?,
            }
        }
        writeln!(out)?;
    }
    Ok(ExitCode::SUCCESS)
}

pub fn urdf(a: &Query) -> Result<ExitCode> {
    let spec = load_arm(&a.arm)?;
    let arm = Arm::new(&spec);
    let modes = parse_modes(&spec, a.modes.as_deref())?;
    let q = q_or_default(&spec, a.q.as_deref());
    let text = urdf_export::export(&arm, &modes, &q)?;
    std::io::stdout().lock().write_all(text.as_bytes())?;
    Ok(ExitCode::SUCCESS)
}

fn batch_one(arm: &Arm, spec: &ArmSpec, req: &Value) -> Result<Value> {
    let cmd = req["cmd"]
        .as_str()
        .context("missing \"cmd\" (fk, jacobian, ik, urdf)")?;
    let modes_s = req.get("modes").and_then(Value::as_str);
    let q: Option<Vec<f64>> = match req.get("q") {
        None | Some(Value::Null) => None,
        Some(v) => {
            Some(serde_json::from_value(v.clone()).context("\"q\" must be an array of numbers")?)
        }
    };
    match cmd {
        "fk" => {
            let modes = parse_modes(spec, modes_s)?;
            fk_value(arm, &modes, &q_or_default(spec, q.as_deref()))
        }
        "jacobian" => {
            let modes = parse_modes(spec, modes_s)?;
            let geometric = req["geometric"].as_bool().unwrap_or(false);
            jacobian_value(arm, &modes, &q_or_default(spec, q.as_deref()), geometric)
        }
        "ik" => {
            let target: Vec<f64> = serde_json::from_value(req["target"].clone())
                .context("\"target\" must be [x, y, z]")?;
            if target.len() != 3 {
                bail!("\"target\" must be [x, y, z]");
            }
            let modes = ik_modes(spec, modes_s)?;
            let free = req["free"].as_f64();
            let numeric = req["numeric"].as_bool().unwrap_or(false);
            let seed = req["seed"].as_u64().unwrap_or(1);
            Ok(ik_value(arm, modes.as_ref(), &target, free, numeric, seed)?)
        }
        "urdf" => {
            let modes = parse_modes(spec, modes_s)?;
            Ok(
                json!({"urdf": urdf_export::export(arm, &modes, &q_or_default(spec, q.as_deref()))?}),
            )
        }
        other => bail!("unknown cmd {other:?} (fk, jacobian, ik, urdf)"),
    }
}

pub fn batch(a: &ArmArgs) -> Result<ExitCode> {
    let spec = load_arm(a)?;
    let arm = Arm::new(&spec);
    let stdin = std::io::stdin();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut failures = 0usize;
    for (n, line) in stdin.lock().lines().enumerate() {
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = serde_json::from_str::<Value>(&line)
            .context("not JSON")
            .and_then(|req| {
                let mut v = batch_one(&arm, &spec, &req)?;
                if let Some(id) = req.get("id") {
                    v["id"] = id.clone();
                }
                Ok(v)
            });
        let v = reply.unwrap_or_else(|e| {
            failures += 1;
            json!({"error": format!("{e:#}"), "line": n + 1})
        });
        serde_json::to_writer(&mut out, &v)?;
        writeln!(out)?;
    }
    out.flush()?;
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn fmt_vec(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}
