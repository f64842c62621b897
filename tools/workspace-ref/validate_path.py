#!/usr/bin/env python3
"""Independent check of a `pbt plan --json` path (two-unit reference arm: large + medium, no tool,
every capsule r = 0.03), sharing no code with the planner: the conventions' FK and exact
segment-box distance of `workspace_ref.py`, the scene's boxes typed in from the conventions.

Checks: every waypoint and 8 states interpolated between consecutive ones collision-free;
consecutive waypoints of one mode string at most RESOLUTION apart (largest joint change);
a mode change only between two waypoints with the same q, the switching units at θ = 0, and at
least the clutch dwell between them; joint limits (φ in [-π, π], θ_P in [0, π], θ_B in [-2, 2]);
time never runs backwards; the last waypoint at the goal (--goal MODES:q…) or its tool point at
the target (--target x,y,z, within 1 mm) if given.

`--arm ur5` checks the UR5 with one small unit and the wrist config's 2 cm tool instead (the
conventions' DH table and link radii, the unit's own radius 0.02); `--scene-file F` reads the
boxes of a scene file (objects with a `box` and no `mass`: a movable object is no obstacle)
instead of a reference scene typed in here.

    pbt plan --scene table --from … --to … --json | validate_path.py --scene table [--goal BB:…]

Prints a JSON summary, exits 1 with the first violation.
"""
import argparse
import json
import sys

import tomllib

import numpy as np

import workspace_ref as ref

UNITS = [(ref.LARGE[0], ref.LARGE[1], 0.03), (ref.MEDIUM[0], ref.MEDIUM[1], 0.03)]
# (units, host, tool) per --arm.
ARMS = {"two": (UNITS, False, 0.0), "ur5": ([ref.SMALL], True, 0.02)}
ARM = ARMS["two"]


def collides(q, modes, boxes):
    q = np.atleast_2d(np.asarray(q, float))
    units, host, tool = ARM
    pieces, _, _ = ref.chain(q, units, modes, host, tool)
    hit = np.zeros(q.shape[0], bool)
    for a, b, r in pieces:
        for lo, hi in boxes:
            hit |= ref.seg_box_dist_sq(a, b, lo, hi) <= r * r
    return hit


def fail(msg):
    print(json.dumps({"ok": False, "violation": msg}))
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene")
    ap.add_argument("--scene-file")
    ap.add_argument("--arm", choices=sorted(ARMS), default="two")
    ap.add_argument("--target")
    ap.add_argument("--resolution", type=float, default=0.01)
    ap.add_argument("--clutch", type=float, default=0.25)
    ap.add_argument("--goal")
    a = ap.parse_args()
    global ARM
    ARM = ARMS[a.arm]
    first = 6 if ARM[1] else 0
    plan = json.load(sys.stdin)
    if not plan.get("ok"):
        fail(f"no plan: {plan.get('error')}")
    if a.scene_file:
        with open(a.scene_file, "rb") as f:
            objects = tomllib.load(f).get("object", [])
        boxes = [ref.box(o["box"]["lo"], o["box"]["hi"]) for o in objects
                 if "box" in o and "mass" not in o]
    else:
        boxes, _ = ref.SCENES[a.scene]
    wps = plan["waypoints"]
    checked = 0
    for k, w in enumerate(wps):
        q, m = np.array(w["q"]), w["modes"]
        for i, mode in enumerate(m):
            phi, th = q[first + 2 * i], q[first + 2 * i + 1]
            lo, hi = (0.0, np.pi) if mode == "P" else (-2.0, 2.0)
            if not (-np.pi - 1e-9 <= phi <= np.pi + 1e-9 and lo - 1e-9 <= th <= hi + 1e-9):
                fail(f"waypoint {k}: joint limits of unit {i + 1} ({mode}): φ {phi}, θ {th}")
        if k == 0:
            continue
        p = wps[k - 1]
        qa, qb = np.array(p["q"]), q
        if w["t"] < p["t"] - 1e-12:
            fail(f"waypoint {k}: time runs backwards")
        if p["modes"] != m:
            if np.max(np.abs(qa - qb)) > 1e-12:
                fail(f"waypoint {k}: the modes change while the arm moves")
            for i, (x, y) in enumerate(zip(p["modes"], m)):
                if x != y and abs(qa[first + 2 * i + 1]) > 1e-9:
                    fail(f"waypoint {k}: unit {i + 1} switches at θ = {qa[first + 2 * i + 1]}")
            if w["t"] - p["t"] < a.clutch - 1e-9:
                fail(f"waypoint {k}: clutch dwell {w['t'] - p['t']} s")
            continue
        if np.max(np.abs(qa - qb)) > a.resolution + 1e-9:
            fail(f"waypoint {k}: {np.max(np.abs(qa - qb))} rad from the previous one")
        s = np.linspace(0.0, 1.0, 10)[:, None]
        states = qa + (qb - qa) * s
        hit = collides(states, m, boxes)
        checked += len(states)
        if hit.any():
            fail(f"waypoint {k}: state {states[np.argmax(hit)].tolist()} in {m} collides")
    if a.goal:
        modes, qs = a.goal.split(":")
        goal = np.array([float(v) for v in qs.split(",")])
        last = wps[-1]
        if last["modes"] != modes or np.max(np.abs(np.array(last["q"]) - goal)) > 1e-9:
            fail(f"ends at {last['modes']}:{last['q']}, not at the goal")
    if a.target:
        target = np.array([float(v) for v in a.target.split(",")])
        units, host, tool = ARM
        last = wps[-1]
        _, tip, _ = ref.chain(np.atleast_2d(last["q"]), units, last["modes"], host, tool)
        if np.linalg.norm(tip[0] - target) > 1e-3:
            fail(f"ends with the tool at {tip[0].tolist()}, not at the target {target.tolist()}")
    switches = sum(1 for x, y in zip(wps, wps[1:]) if x["modes"] != y["modes"])
    print(json.dumps({"ok": True, "waypoints": len(wps), "states_checked": checked, "switches": switches}))


if __name__ == "__main__":
    main()
