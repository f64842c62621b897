#!/usr/bin/env python3
"""Reads a `pbt workspace --rerun save:FILE` recording back with the rerun SDK (0.36.3) and prints,
as JSON, the number of points of every `/world/<scene>/<mode>` cloud and the obstacle boxes'
labels per scene, so a test can hold them against `pbt workspace --json`.

    check_points_rrd.py FILE.rrd
"""
import json
import sys
import warnings

import rerun.experimental as rx


def main(rrd):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        store = rx.RrdReader(rrd).stream().collect()
    table = store.reader(None).to_arrow_table().to_pylist()
    if len(table) != 1:
        sys.exit(f"check_points_rrd: FAIL: expected one static row, got {len(table)}")
    row = table[0]
    clouds, obstacles = {}, {}
    for name, value in row.items():
        if value is None:
            continue
        entity, _, component = name.partition(":")
        parts = entity.strip("/").split("/")
        if component == "Points3D:positions":
            clouds[f"{parts[1]}/{parts[2]}"] = len(value)
        elif component == "Boxes3D:labels":
            obstacles[parts[1]] = list(value)
    json.dump({"clouds": clouds, "obstacles": obstacles}, sys.stdout)
    print()


if __name__ == "__main__":
    main(sys.argv[1])
