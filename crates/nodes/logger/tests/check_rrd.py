#!/usr/bin/env python3
"""Reads a pbt-logger recording back with the rerun SDK of the same version (0.36.3) and checks
it against what pbt-logger-replay published.

    check_rrd.py RUN.rrd PUBLISHED.json SUMMARY.json

PUBLISHED.json is written by `pbt-logger-replay --published`, SUMMARY.json is the logger's
`--json` summary line. Checks: entity paths; per module, the rows of the state record are exactly
the published (sequence, stamp, φ, θ) minus the samples the logger reports as missed, with every
field at its width; command, kinematics and dynamics records (fields, widths, no `seq`, row
counts); that every plot of the blueprint maps a component the recording has; the mode lane; the 3D frames decimated by the samples' own
time; static capsules with the units' radii; the rods cleared at the switch to B; events.
Needs `pip install "rerun-sdk[datafusion]==0.36.3"`.
"""
import json
import sys
import warnings

try:
    import rerun as rr
    import rerun.experimental as rx
except ImportError:  # pragma: no cover
    sys.exit('rerun SDK missing: python3 -m pip install "rerun-sdk[datafusion]==0.36.3"')

GEOMETRY_HZ = 50


def fail(msg):
    sys.exit(f"check_rrd: FAIL: {msg}")


def ns(series):
    return [int(x) for x in series.astype("int64")]


def main(rrd, published, summary):
    if rr.__version__ != "0.36.3":
        fail(f"rerun-sdk {rr.__version__}, the logger writes with 0.36.3")
    pub = json.load(open(published))
    summ = json.load(open(summary))["summary"]
    with warnings.catch_warnings():
        # `stream()` reads every chunk (with or without a footer: --no-footer files warn).
        warnings.simplefilter("ignore")
        store = rx.RrdReader(rrd).stream().collect()
    schema = store.schema()
    entities = set(schema.entity_paths())
    indexes = {c.name for c in schema.index_columns()}
    if indexes != {"stamp", "seq"}:
        fail(f"timelines {sorted(indexes)}, expected exactly stamp and seq (no logger clock)")

    n = pub["modules"]
    frames = "/world/arm/frames" + "".join(f"/u{k}/motor_top/mid/unit_end" for k in range(1, n + 1))
    full = not pub["states_only"]
    required = {"/world", "/world/arm/ee_trail", frames + "/ee",
                f"/health/jitter_us/{pub['node_name']}", f"/health/missed_cycles/{pub['node_name']}",
                "/health/jitter_us/logger", "/health/state/logger", "/logger/dropped", "/logger/lag_ms"}
    if full:
        required |= {"/events", "/arm/kinematics", "/arm/dynamics"}
    for k in range(1, n + 1):
        leaves = ["state", "motor_temperature", "mode", "clutch", "fault_flags"]
        if full:
            leaves += ["cmd", "cmd/control", "motor_torque_limit"]
        for leaf in leaves:
            required.add(f"/modules/{k}/{leaf}")
        for leaf in ["motor", "rod1", "rod4", "half_link1", "half_link2"]:
            required.add(f"/world/arm/links/u{k}/{leaf}")
    missing = sorted(required - entities)
    if missing:
        fail(f"entity paths missing: {missing}")

    def rows(path, index="stamp"):
        return store.reader(index=index, contents=path).to_pandas()

    def record(path, archetype, widths, seq):
        """The rows of a full-rate record: every field in every row, at its width; the `seq`
        timeline only where the record keeps it."""
        df = rows(path)
        for field, width in widths.items():
            col = f"{path}:{archetype}:{field}"
            if col not in df.columns:
                fail(f"{path}: no component {archetype}:{field} (columns {list(df.columns)})")
            if width is None:  # the unit's motor count: the same in every row
                width = len(df[col].iloc[0]) if len(df) and df[col].iloc[0] is not None else 1
            bad = [v for v in df[col] if v is None or len(v) != width or width < 1]
            if bad:
                fail(f"{path}: {len(bad)} of {len(df)} rows without {width} values of {field}")
        if seq != bool(df["seq"].notna().all()) or (not seq and df["seq"].notna().any()):
            fail(f"{path}: seq timeline {'missing' if seq else 'present'}")
        return df

    # Module states: every published sample is a row with its own sequence and stamp, or counted.
    missed_states = summ["missed"][0]
    total_rows = 0
    total_pub = 0
    for k in range(1, n + 1):
        sent = pub["states"][str(k)]
        df = rows(f"/modules/{k}/state")
        width = len(df[f"/modules/{k}/state:pbt.ModuleState:motor_current"].iloc[0])
        if width < 1:
            fail(f"module {k}: no motor currents")
        record(f"/modules/{k}/state", "pbt.ModuleState",
               {"q": 2, "q_rate": 2, "motor_current": width}, seq=True)
        got = list(zip(df["seq"].tolist(), ns(df["stamp"])))
        want = [(s[0], s[1]) for s in sent]
        if missed_states == 0 and got != want:
            bad = next(i for i, (a, b) in enumerate(zip(got + [None] * len(want), want)) if a != b)
            fail(f"module {k}: {len(got)} rows vs {len(want)} published; first difference at "
                 f"row {bad}: {got[bad] if bad < len(got) else None} vs {want[bad]}")
        if not set(got) <= set(want):
            fail(f"module {k}: rows with a (seq, stamp) that was never published")
        values = {(s[0], s[1]): (s[2], s[3]) for s in sent}
        col = f"/modules/{k}/state:pbt.ModuleState:q"
        for (key, v) in zip(got, df[col].tolist()):
            if (float(v[0]), float(v[1])) != values[key]:
                fail(f"module {k} seq {key[0]}: φ, θ = {list(v)}, published {values[key]}")
        total_rows += len(got)
        total_pub += len(want)
        modes = [x[0] for x in rows(f"/modules/{k}/mode")[f"/modules/{k}/mode:StateChange:state"]]
        if modes != pub["mode_changes"][str(k)]:
            fail(f"module {k}: mode lane {modes}, published {pub['mode_changes'][str(k)]}")
        if full:
            cmd = record(f"/modules/{k}/cmd", "pbt.ModuleCommand",
                         {"q": 2, "q_rate": 2, "torque_ff": 2}, seq=False)
            cmds, sent_cmds = len(cmd), pub["commands"][str(k)]
            if cmds + summ["missed"][1] < sent_cmds or cmds > sent_cmds:
                fail(f"module {k}: {cmds} command rows, {sent_cmds} published")
    if total_rows + missed_states != total_pub:
        fail(f"{total_rows} state rows + {missed_states} reported missed != {total_pub} published")
    if missed_states > 0.05 * total_pub:
        fail(f"{missed_states} of {total_pub} state samples missed")
    if summ["dropped"] != 0:
        print(f"check_rrd: note: the logger dropped {summ['dropped']} samples (queue full)")

    if full:
        kin = record("/arm/kinematics", "pbt.ArmKinematics",
                     {"ee_position": 3, "manipulability": 1}, seq=False)
        widths = {"min_torque_margin": 1}
        for k in range(1, n + 1):
            widths[f"joint_torque_{k}"] = 2
            widths[f"motor_torque_{k}"] = None
        dyn = record("/arm/dynamics", "pbt.DynamicsOutput", widths, seq=False)
        for m, path, key, kind in [(len(kin), "/arm/kinematics", "kinematics", 2),
                                   (len(dyn), "/arm/dynamics", "dynamics", 3)]:
            if m + summ["missed"][kind] != pub[key]:
                fail(f"{path}: {m} rows + {summ['missed'][kind]} missed, {pub[key]} published")

    # The viewer layout plots the records through component mappings: each must name a
    # component that the entity it overrides has.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = rx.RrdReader(rrd)
        blueprint = reader.stream(store=reader.blueprints()[0]).collect()
    bp = blueprint.reader(index="blueprint", contents="/view/**").to_pandas()
    components = {(c.entity_path, c.component) for c in schema.component_columns()}
    mapped = 0
    for col in [c for c in bp.columns if c.endswith(":VisualizerInstruction:component_map")]:
        entity = "/" + col.split("/overrides/", 1)[1].split("/visualizers/", 1)[0]
        for maps in bp[col].dropna():
            for mp in maps:
                if entity not in entities and not full:
                    continue  # commands and dynamics were not published
                if (entity, mp["source_component"]) not in components:
                    fail(f"the blueprint plots {mp['source_component']} of {entity}, which the "
                         f"recording does not have")
                mapped += 1
    if mapped < (8 * n + 3 if full else 3 * n):
        fail(f"the blueprint maps {mapped} record fields onto plots")

    # 3D: decimated by the samples' own stamps (module 1's stream triggers), one transform row per
    # 3D frame for a frame that moves every step (motor_top turns with φ1), its seq = module 1's
    # sequence number; the end effector (fixed to its parent) has far fewer.
    period = round(1e9 / GEOMETRY_HZ)
    due = None
    expect = []
    for seq, stamp, _, _ in pub["states"]["1"]:
        if due is None or stamp >= due:
            expect.append((seq, stamp))
            due = due + period if due is not None and due + period > stamp else stamp + period
    top = rows("/world/arm/frames/u1/motor_top")
    got = list(zip(top["seq"].tolist(), ns(top["stamp"])))
    if missed_states == 0 and summ["geometry_frames"] != len(expect):
        fail(f"{summ['geometry_frames']} 3D frames logged, {len(expect)} expected at "
             f"{GEOMETRY_HZ} Hz of sample time")
    # Transforms are logged on change: a frame whose pose did not move (φ1 at a turning point,
    # symmetric around two 3D frames) has no row there.
    # A state the logger missed shifts its decimation from there on: then every row must still be
    # a published module-1 state, but not necessarily one of this reconstruction's.
    allowed = set(expect) if missed_states == 0 else {(q, t) for q, t, _, _ in pub["states"]["1"]}
    if not set(got) <= allowed or len(got) < 0.95 * len(expect):
        extra = sorted(set(got) - allowed)[:3]
        fail(f"u1/motor_top frame: {len(got)} rows for {len(expect)} 3D frames at "
             f"{GEOMETRY_HZ} Hz of sample time ({missed_states} states missed; not at a 3D "
             f"frame: {extra})")
    ee_rows = len(rows(frames + "/ee"))
    if not 1 <= ee_rows < len(expect) // 2:
        fail(f"end-effector frame: {ee_rows} rows; it is fixed to its parent (on-change logging)")

    # Static geometry with the units' radii; rods only before the switch, half-links after.
    static = store.reader(index=None, contents="/world/arm/links/**").to_pandas()
    radii = {c: static[c].iloc[0] for c in static.columns if c.endswith("Capsules3D:radii")
             and static[c].iloc[0] is not None}
    for k in range(1, n + 1):
        r = radii.get(f"/world/arm/links/u{k}/motor:Capsules3D:radii")
        if r is None or abs(float(r[0]) - pub["radii"][k - 1]) > 1e-6:
            fail(f"u{k} motor capsule radius {r}, the unit's radius is {pub['radii'][k - 1]} m")
    rod = rows("/world/arm/links/u1/rod1")
    half = rows("/world/arm/links/u1/half_link1")
    hl = half.dropna(subset=["/world/arm/links/u1/half_link1:Capsules3D:lengths"])
    if len(hl) == 0:
        fail("no half-link capsule was logged after the switch to B")
    first_b = ns(hl["stamp"])[0]
    col = "/world/arm/links/u1/rod1:Transform3D:translation"
    rod_tf = rod[[v is not None and len(v) > 0 for v in rod[col]]]
    if len(rod_tf) == 0 or max(ns(rod_tf["stamp"])) >= first_b:
        fail("rod transforms after the switch to B (they should be cleared)")
    tomb = store.reader(index="stamp", contents="/world/arm/links/u1/rod1",
                        include_tombstone_columns=True).to_pandas()
    clear_cols = [c for c in tomb.columns if "Clear" in c]
    if not clear_cols or ns(tomb.dropna(subset=clear_cols[:1])["stamp"])[-1] != first_b:
        fail(f"rod1 is not cleared at the switch ({clear_cols})")

    events = rows("/events") if "/events" in entities else None
    texts = [t[0] for t in events["/events:TextLog:text"]] if events is not None else []
    if len(texts) < len(pub["events"]):
        fail(f"{len(texts)} event lines, {len(pub['events'])} events published")
    for needle in ["mode_switch_done", "fault", "fault cleared", "replay started"] * full:
        if not any(needle in t for t in texts):
            fail(f"no event line contains {needle!r}: {texts}")

    stamps = ns(rows("/modules/1/state")["stamp"])
    print(f"check_rrd: OK: {len(entities)} entities, {total_rows} state rows for {total_pub} "
          f"published ({missed_states} missed), {len(got)} 3D frames, {len(texts)} event lines, "
          f"stamps {stamps[0]}…{stamps[-1]} ns")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
