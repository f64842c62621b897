#!/usr/bin/env python3
"""Reads a pbt-logger recording of a run with `world/state` back with the rerun SDK (0.36.3) and
checks the simulated world in it against what pbt-logger-replay published:

- every movable object's shape is static under /world/objects/<name>/shape, labelled with its
  name, and obstacles stay under /world/scene/;
- its Transform3D translation rows under /world/objects/<name> move monotonically along the
  published line and end at the last published offset (within 0.1 mm, the logger's threshold);
- /world/contacts has a row with the published contact's point and label, and a later empty
  row (the contact cleared).

PUBLISHED.json may say `"tolerance_m": T` (how far the end may be from `world_last`),
`"straight": false` (the objects did not move along a line) and
`"expect_contact": false` (a run without contacts: only the objects are checked).

    check_world_rrd.py RUN.rrd PUBLISHED.json
"""
import json
import sys
import warnings

import rerun.experimental as rx


def fail(msg):
    sys.exit(f"check_world_rrd: FAIL: {msg}")


def main(rrd, published):
    pub = json.load(open(published))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = rx.RrdReader(rrd).stream().collect()
    entities = set(store.schema().entity_paths())
    static = store.reader(None).to_arrow_table().to_pylist()
    labels = {}
    for row in static:
        for name, value in row.items():
            if name.endswith(":labels") and value:
                labels[name.split(":")[0]] = list(value)
    report = {"objects": {}}
    for name, last in pub["world_last"].items():
        ent = "/world/objects/" + name.replace(" ", "_")
        if labels.get(ent + "/shape") != [name]:
            fail(f"{name}: no static shape labelled at {ent}/shape; have {sorted(labels)}")
        if labels.get("/world/scene/" + name.replace(" ", "_")):
            fail(f"{name} is movable but drawn as an obstacle too")
        rows = store.reader("stamp", contents=ent).to_arrow_table().to_pylist()
        col = f"{ent}:Transform3D:translation"
        ts = [r[col] for r in rows if r.get(col) is not None]
        ts = [t[0] if isinstance(t[0], (list, tuple)) else t for t in ts]
        if len(ts) < 10:
            fail(f"{name}: {len(ts)} translation rows")
        xs = [t[0] for t in ts]
        if pub.get("straight", True) and any(b < a - 1e-6 for a, b in zip(xs, xs[1:])):
            fail(f"{name}: x does not grow along the line: {xs[:5]}…")
        end = ts[-1]
        err = max(abs(end[i] - last[i]) for i in range(3))
        if err > pub.get("tolerance_m", 1.5e-4):
            fail(f"{name}: ends at {end}, published {last} (off by {err})")
        report["objects"][name] = {"rows": len(ts), "end": end}
    if not pub.get("expect_contact", True):
        print(json.dumps(report, ensure_ascii=False))
        return
    path = "/world/contacts"
    if path not in entities:
        fail(f"no {path}")
    rows = store.reader("stamp", contents=path).to_arrow_table().to_pylist()
    pos_col, lab_col = f"{path}:Points3D:positions", f"{path}:Points3D:labels"
    seen = [(r.get(pos_col), r.get(lab_col)) for r in rows if r.get(pos_col) is not None]
    hits = [i for i, (p, l) in enumerate(seen) if p and l and "screen" in l[0]]
    if not hits:
        fail(f"no contact with the screen drawn: {seen}")
    p = seen[hits[0]][0][0]
    if max(abs(p[0] - 0.26), abs(p[1]), abs(p[2] - 0.3)) > 1e-5:
        fail(f"contact drawn at {p}, published (0.26, 0, 0.3)")
    if not any(not seen[i][0] for i in range(hits[0] + 1, len(seen))):
        fail(f"the contact is never cleared: {seen}")
    report["contact_label"] = seen[hits[0]][1][0]
    print(json.dumps(report, ensure_ascii=False))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
