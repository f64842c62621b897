"""Reads a launch's recording among a scene back with the rerun SDK (0.36.3): every obstacle of
the scene drawn under /world/scene/<name> with its label, and the planned trajectories' mode
switches as labelled points.

    check_scene_rrd.py RUN.rrd OBJECT[,OBJECT…]
"""
import json
import sys
import warnings

import rerun.experimental as rx


def main(rrd, objects):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = rx.RrdReader(rrd).stream().collect()
    entities = set(store.schema().entity_paths())
    static = store.reader(None).to_arrow_table().to_pylist()
    labels = {}
    for row in static:
        for name, value in row.items():
            if name.startswith("/world/scene/") and name.endswith(":labels") and value:
                labels[name.split(":")[0]] = list(value)
    missing = [o for o in objects if labels.get(f"/world/scene/{o.replace(' ', '_')}") != [o]]
    if missing:
        sys.exit(f"check_scene_rrd: FAIL: obstacles not drawn: {missing}; have {sorted(labels)}")
    path = "/world/arm/planned_switches"
    if path not in entities:
        sys.exit(f"check_scene_rrd: FAIL: no {path}")
    rows = store.reader("stamp", contents=path).to_arrow_table().to_pylist()
    switches = [l for r in rows for l in (r.get(f"{path}:Points3D:labels") or [])]
    if not switches:
        sys.exit("check_scene_rrd: FAIL: no mode switch drawn")
    print(json.dumps({"obstacles": sorted(labels), "switches": switches}, ensure_ascii=False))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2].split(","))
