#!/usr/bin/env python3
"""OMPL 2.0.1's RRTConnect (the PyPI `ompl` wheel) on the problems of `cargo bench -p
pbt-planning`, calling our collision checker (`libpbt_collision_capi.so`, the C ABI of
pbt-collision) as its state validity checker: the same checker, the same fixed-mode pairs, the
same 0.01 rad validation step (OMPL's motion resolution is set to 0.01 in its L2 metric, which
bounds every joint's step by 0.01 as ours does), a 2 s budget, no simplification.

    .venv/bin/python3 -m pip install -r tools/ompl-bench/requirements.txt
    cargo build --release -p pbt-collision-capi
    PBT_PLAN_PAIRS=/tmp/pairs.json cargo bench -p pbt-planning --bench planning
    .venv/bin/python3 tools/ompl-bench/ompl_bench.py /tmp/pairs.json [target/release/libpbt_collision_capi.so]

Prints, per scene, success and median planning time for OMPL and for ours (from the same run's
JSON), and the ratio. OMPL calls the checker through Python (its bindings call back into the
interpreter for every state); the overhead of one such call is measured and printed too.
"""
import ctypes
import json
import math
import statistics
import sys
import time
from collections import defaultdict

from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou


def main(pairs_path, lib_path="target/release/libpbt_collision_capi.so"):
    ou.setLogLevel(ou.LOG_WARN)
    lib = ctypes.CDLL(lib_path)
    lib.pbt_checker_open.restype = ctypes.c_void_p
    lib.pbt_checker_open.argtypes = [ctypes.c_char_p]
    lib.pbt_checker_free.restype = ctypes.c_int
    lib.pbt_checker_free.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t, ctypes.c_char_p]
    lib.pbt_checker_close.argtypes = [ctypes.c_void_p]
    pairs = json.load(open(pairs_path))
    rows = defaultdict(lambda: {"n": 0, "ompl": [], "ours": [], "calls": 0, "call_s": 0.0})
    handles = {}
    for p in pairs:
        scene, modes = p["scene"], p["modes"]
        if scene not in handles:
            handles[scene] = lib.pbt_checker_open(p["scene_file"].encode())
        h = handles[scene]
        if not h:
            sys.exit(f"ompl_bench: cannot open the checker for {p['scene_file']}")
        row = rows[scene]
        row["n"] += 1
        if p["ours_us"] is not None:
            row["ours"].append(p["ours_us"])
        space = ob.RealVectorStateSpace(4)
        bounds = ob.RealVectorBounds(4)
        for i, m in enumerate(modes):
            lo, hi = (0.0, math.pi) if m == "P" else (-2.0, 2.0)
            bounds.setLow(2 * i, -math.pi)
            bounds.setHigh(2 * i, math.pi)
            bounds.setLow(2 * i + 1, lo)
            bounds.setHigh(2 * i + 1, hi)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        buf = (ctypes.c_double * 4)()
        mb = modes.encode()

        def valid(state, buf=buf, h=h, mb=mb, row=row):
            for i in range(4):
                buf[i] = state[i]
            return lib.pbt_checker_free(h, buf, 4, mb) == 1

        si.setStateValidityChecker(valid)
        si.setStateValidityCheckingResolution(0.01 / space.getMaximumExtent())
        si.setup()
        start, goal = space.allocState(), space.allocState()
        for i in range(4):
            start[i] = p["start"][i]
            goal[i] = p["goal"][i]
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        planner.setProblemDefinition(pdef)
        planner.setup()
        t = time.perf_counter()
        solved = planner.solve(2.0)
        dt = (time.perf_counter() - t) * 1e6
        if bool(solved) and pdef.hasExactSolution():
            row["ompl"].append(dt)
    # The cost of one Python-mediated checker call, on a free state.
    h = next(iter(handles.values()))
    buf = (ctypes.c_double * 4)(0.0, math.pi, 0.0, math.pi)
    n, t = 20000, time.perf_counter()
    for _ in range(n):
        lib.pbt_checker_free(h, buf, 4, b"PP")
    per_call_us = (time.perf_counter() - t) / n * 1e6
    out = []
    for scene, r in rows.items():
        med = lambda v: statistics.median(v) if v else float("nan")
        out.append({
            "scene": scene, "pairs": r["n"],
            "ompl_solved": len(r["ompl"]), "ompl_median_us": med(r["ompl"]),
            "ours_solved": len(r["ours"]), "ours_median_us": med(r["ours"]),
            "ours_over_ompl": med(r["ours"]) / med(r["ompl"]) if r["ompl"] and r["ours"] else None,
        })
    for h in handles.values():
        if h:
            lib.pbt_checker_close(h)
    print(json.dumps({"rows": out, "checker_call_from_python_us": per_call_us}, indent=1))


if __name__ == "__main__":
    main(*sys.argv[1:])
