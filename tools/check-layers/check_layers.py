#!/usr/bin/env python3
"""Fails when a crate reaches up the layer stack (see ARCHITECTURE.md).

Reads `cargo metadata` (normal dependencies only: build tools such as bindgen do not ship, and
dev-dependencies may reach up, since tests
run whole processes) and checks, for every workspace crate:
  1. it depends only on workspace crates of its own layer or below;
  2. no forbidden external crate is in its transitive dependencies (math never touches shared
     memory, plugin loading, CAN or rerun; only the logger has rerun).
A workspace crate missing from LAYERS is an error too, so that the table stays complete.
"""
import json
import subprocess
import sys

# layer: 0 model, 1 math libraries, 2 messages/IPC/driver SDK, 3 processes and plugins, 4 launcher/CLI
LAYERS = {
    "pbt-model": 0,
    "pbt-kinematics": 1,
    "pbt-dynamics": 1,
    "pbt-planning": 1,
    "pbt-msgs": 2,
    "pbt-ipc": 2,
    "pbt-driver-sdk": 2,
    "pbt-plugin-host": 2,
    "pbt-nodes": 3,
    "pbt-node-kinematics": 3,
    "pbt-node-dynamics": 3,
    "pbt-node-planner": 3,
    "pbt-node-driver": 3,
    "pbt-node-logger": 3,
    "pbt-plugin-sim": 3,
    "pbt-plugin-myactuator-can": 3,
    "pbt-plugin-template": 3,
    "pbt-plugin-testing-wrong-abi": 3,
    "pbt-plugin-testing-missing-symbol": 3,
    "pbt-plugin-testing-panic-configure": 3,
    "pbt-plugin-testing-panic-write": 3,
    "pbt-plugin-testing-tls-pinned": 3,
    "pbt-launcher": 4,
    "pbt-cli": 4,
    "pbt-ipc-bench": 4,
    "pbt-e2e": 4,
    "pbt-pipeline-bench": 4,
}

MATH = {"pbt-model", "pbt-kinematics", "pbt-dynamics", "pbt-planning"}
IO_CRATES = {"iceoryx2", "libloading", "rerun", "socketcan"}
FORBIDDEN = {name: IO_CRATES for name in MATH}
FORBIDDEN.update({
    "pbt-msgs": {"libloading", "rerun", "socketcan"},
    "pbt-ipc": {"libloading", "rerun", "socketcan"},
    "pbt-driver-sdk": {"iceoryx2", "rerun", "libloading"},
})
ONLY_LOGGER_HAS = {"rerun"}
PLUGIN_ALLOWED = {"pbt-driver-sdk", "pbt-model", "pbt-kinematics", "pbt-dynamics"}


def check(meta):
    """Violations in a `cargo metadata` document, as messages."""
    pkgs = {p["id"]: p for p in meta["packages"]}
    members = set(meta["workspace_members"])
    deps = {}
    for node in meta["resolve"]["nodes"]:
        deps[node["id"]] = [
            d["pkg"] for d in node["deps"]
            if any(k["kind"] is None for k in d["dep_kinds"])
        ]

    def closure(pid):
        seen, stack = set(), [pid]
        while stack:
            for d in deps.get(stack.pop(), []):
                if d not in seen:
                    seen.add(d)
                    stack.append(d)
        return seen

    errors = []
    for pid in sorted(members, key=lambda i: pkgs[i]["name"]):
        name = pkgs[pid]["name"]
        if name not in LAYERS:
            errors.append(f"{name}: not in the layer table of tools/check-layers/check_layers.py")
            continue
        direct = {pkgs[d]["name"] for d in deps.get(pid, [])}
        for d in sorted(direct):
            if d in LAYERS and LAYERS[d] > LAYERS[name]:
                errors.append(f"{name} (layer {LAYERS[name]}) depends on {d} (layer {LAYERS[d]})")
        if name.startswith("pbt-plugin-"):
            extra = sorted(d for d in direct if d.startswith("pbt-") and d not in PLUGIN_ALLOWED)
            if extra:
                errors.append(f"{name}: a plugin depends on the driver SDK (and math libraries) only, not {extra}")
        every = {pkgs[d]["name"] for d in closure(pid)}
        for bad in sorted(FORBIDDEN.get(name, set()) & every):
            errors.append(f"{name} must not depend on {bad} (directly or transitively)")
        if name != "pbt-node-logger":
            for bad in sorted(ONLY_LOGGER_HAS & every):
                errors.append(f"{name} depends on {bad}: only pbt-node-logger may")
    return errors, len(members)


def fake_metadata(edges):
    """A minimal `cargo metadata` document: edges are (from, to) package names, all members."""
    names = sorted({n for e in edges for n in e})
    ext = {"iceoryx2", "rerun", "libloading", "socketcan", "nalgebra", "libc"}
    return {
        "packages": [{"id": n, "name": n} for n in names],
        "workspace_members": [n for n in names if n not in ext],
        "resolve": {"nodes": [
            {"id": n, "deps": [{"pkg": b, "dep_kinds": [{"kind": None}]} for a, b in edges if a == n]}
            for n in names
        ]},
    }


def self_test():
    """The checker itself must catch what it is for."""
    cases = [
        ([("pbt-kinematics", "pbt-model"), ("pbt-model", "nalgebra")], 0),
        ([("pbt-kinematics", "pbt-ipc"), ("pbt-ipc", "pbt-msgs")], 1),
        ([("pbt-dynamics", "libc"), ("libc", "iceoryx2")], 1),
        ([("pbt-cli", "pbt-model"), ("pbt-model", "rerun")], 3),
        ([("pbt-node-logger", "rerun")], 0),
        ([("pbt-plugin-sim", "pbt-ipc")], 1),
        ([("pbt-mystery", "pbt-model")], 1),
    ]
    failed = 0
    for edges, want in cases:
        got, _ = check(fake_metadata(edges))
        if len(got) != want:
            failed += 1
            print(f"self-test: {edges}: expected {want} violation(s), got {got}", file=sys.stderr)
    print(f"check-layers self-test: {len(cases) - failed} passed, {failed} failed")
    return failed == 0


def main():
    if not self_test():
        return 1
    meta = json.loads(subprocess.check_output(
        ["cargo", "metadata", "--format-version", "1"], text=True))
    errors, n = check(meta)
    for e in errors:
        print(f"check-layers: {e}", file=sys.stderr)
    print(f"check-layers: {n} crates checked, {len(errors)} violation(s)")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
