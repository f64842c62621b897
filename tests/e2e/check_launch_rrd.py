#!/usr/bin/env python3
"""Reads the recording of a `pbt launch` back with the rerun SDK (0.36.3) and checks what a user
opening it expects: the arm's frames, the planned end-effector path, every module's joint series
on the samples' own timelines, and the task's events.

    check_launch_rrd.py RUN.rrd MODULES
"""
import sys
import warnings

import rerun.experimental as rx


def main(rrd, modules):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = rx.RrdReader(rrd).stream().collect()
    schema = store.schema()
    entities = set(schema.entity_paths())
    indexes = {c.name for c in schema.index_columns()}
    missing = []
    required = ["/world/arm/planned_path", "/world/arm/ee_trail", "/events", "/arm/kinematics", "/arm/dynamics"]
    required += [f"/modules/{k}/{leaf}" for k in range(1, modules + 1) for leaf in ("state", "cmd", "mode", "clutch")]
    for e in required:
        if e not in entities:
            missing.append(e)
    if missing:
        sys.exit(f"check_launch_rrd: FAIL: missing entities {missing}; have {sorted(entities)[:40]}")
    if indexes != {"stamp", "seq"}:
        sys.exit(f"check_launch_rrd: FAIL: timelines {sorted(indexes)}")
    print(f"check_launch_rrd: {len(entities)} entities, planned path and {modules} modules present")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
