#!/usr/bin/env python3
"""Reads a pbt-logger recording with the rerun SDK (0.36.3) and checks its footer (the manifest of
every chunk that rerun writes when the file is closed).

    check_footer.py RUN.rrd footer   # the default: no "legacy format" warning; the manifest opens
                                     # (`RrdReader.store()`) and indexes every row a full scan reads
    check_footer.py RUN.rrd none     # --no-footer: a full scan still reads it, with rerun's
                                     # "legacy format" warning, and `store()` refuses it

Prints one line `check_footer: OK: …`. Needs `pip install "rerun-sdk[datafusion]==0.36.3"`.
"""
import sys
import warnings

try:
    import rerun as rr
    import rerun.experimental as rx
except ImportError:  # pragma: no cover
    sys.exit('rerun SDK missing: python3 -m pip install "rerun-sdk[datafusion]==0.36.3"')

ENTITY = "/modules/1/state"


def fail(msg):
    sys.exit(f"check_footer: FAIL: {msg}")


def main(rrd, expect):
    if rr.__version__ != "0.36.3":
        fail(f"rerun-sdk {rr.__version__}, the logger writes with 0.36.3")
    if expect not in ("footer", "none"):
        sys.exit(__doc__)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        store = rx.RrdReader(rrd).stream().collect()
        rows = len(store.reader(index="stamp", contents=ENTITY).to_pandas())
        try:
            lazy = rx.RrdReader(rrd).store()
            refused = None
        except Exception as e:  # noqa: BLE001 (the SDK raises RuntimeError)
            lazy, refused = None, str(e)
    said = [str(w.message) for w in caught]
    legacy = [m for m in said if "legacy" in m.lower()]
    if rows == 0:
        fail(f"no {ENTITY} rows in {rrd}")

    if expect == "none":
        if not legacy:
            fail(f"no 'legacy format' warning for a file without footer; warnings: {said}")
        if lazy is not None:
            fail(f"RrdReader.store() opened a file that should have no footer: {lazy!r}")
        print(f"check_footer: OK: no footer; {rows} {ENTITY} rows by a full scan; "
              f"rerun says: {legacy[0]!r}; store(): {refused!r}")
        return

    if legacy:
        fail(f"rerun calls the file a legacy format: {legacy}")
    if lazy is None:
        fail(f"RrdReader.store() refused the file (no manifest?): {refused}")
    # The manifest describes every chunk; the rows of the module's temporal chunks must add up to
    # what the full scan reads (so the chunks flushed at shutdown are in the footer too). Its
    # static chunk (the series' names) is one more row, not on the timeline.
    indexed = 0
    for line in lazy.summary().splitlines():
        fields = line.split()
        if fields and fields[0] == ENTITY and "static=False" in fields:
            indexed += int(next(f for f in fields if f.startswith("rows="))[len("rows="):])
    if indexed != rows:
        fail(f"the manifest indexes {indexed} {ENTITY} rows, a full scan reads {rows}")
    entities = set(store.schema().entity_paths())
    manifest_entities = set(lazy.schema().entity_paths())
    if entities != manifest_entities:
        fail(f"entities: full scan {len(entities)}, manifest {len(manifest_entities)}: "
             f"{sorted(entities ^ manifest_entities)[:5]}")
    print(f"check_footer: OK: footer with {len(lazy)} chunks, {len(entities)} entities; "
          f"{rows} {ENTITY} rows, all indexed; no warning")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(*sys.argv[1:])
