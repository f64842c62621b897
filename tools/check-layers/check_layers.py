#!/usr/bin/env python3
"""Fails when the workspace's shape disagrees with the layers it declares (see ARCHITECTURE.md).

Each crate states its layer once, in its own Cargo.toml:

    [package.metadata.pbt]
    layer = "math"

This script reads `cargo metadata` and checks, for every workspace crate:
  1. it declares a known layer, and lives in that layer's folder (`crates/core/…` for model and
     math, `crates/ipc/…`, `crates/drivers/…`, `crates/nodes/…`, `crates/apps/…`, `crates/dev/…`,
     `plugins/…`, `tools/…`, `tests`);
  2. its folder is its package name without the `pbt-` prefix (plugins: without `pbt-plugin-`,
     `/` in nested folders written `-`);
  3. it depends (normal dependencies; build tools do not ship and dev-dependencies may reach up,
     since tests run whole processes) only on workspace crates of its own layer or below;
  4. no forbidden external crate is in its transitive dependencies (math never touches shared
     memory, plugin loading, CAN or rerun; only the logger has rerun); plugins depend on the
     plugin SDK and the math libraries only;
  5. the crate tables of ARCHITECTURE.md and README.md name every crate, with the layer and folder
     the metadata gives.
It checks itself on synthetic graphs first (an upward edge must fail).
"""
import json
import pathlib
import re
import subprocess
import sys

# layer name -> (rank, folder its crates live in, relative to the workspace root)
LAYERS = {
    "model": (0, "crates/core"),
    "math": (1, "crates/core"),
    "ipc": (2, "crates/ipc"),
    "driver": (2, "crates/drivers"),
    "node": (3, "crates/nodes"),
    "plugin": (3, "plugins"),
    "app": (4, "crates/apps"),
    "dev": (5, "crates/dev"),
    "tool": (5, "tools"),
    "test": (5, "tests"),
}

IO_CRATES = {"iceoryx2", "libloading", "rerun", "socketcan"}
FORBIDDEN_BY_LAYER = {
    "model": IO_CRATES,
    "math": IO_CRATES,
    "ipc": {"libloading", "rerun", "socketcan"},
    # A plugin is loaded into the driver host, which has iceoryx2 already: a second copy in the
    # same process hands out colliding node and port ids (measured: "Unable to deregister node").
    "plugin": {"iceoryx2", "rerun"},
}
FORBIDDEN_BY_CRATE = {
    "pbt-plugin-sdk": {"iceoryx2", "rerun", "libloading"},
    "pbt-myactuator-protocol": {"iceoryx2", "rerun", "libloading", "socketcan"},
    "pbt-world-link": {"iceoryx2", "rerun", "libloading", "socketcan"},
    "pbt-serial-line": {"iceoryx2", "rerun", "libloading", "socketcan"},
}
ONLY_LOGGER_HAS = {"rerun"}
PLUGIN_ALLOWED_LAYERS = {"model", "math"}
PLUGIN_ALLOWED_CRATES = {"pbt-plugin-sdk", "pbt-myactuator-protocol", "pbt-dynamixel-protocol",
                         "pbt-serial-line", "pbt-world-link"}


def expected_name(folder):
    """The package name a crate in `folder` (relative to the root) must have."""
    parts = folder.split("/")
    if parts[0] == "plugins":
        return "pbt-plugin-" + "-".join(parts[1:])
    return "pbt-" + parts[-1]


def check(meta, root):
    """Violations in a `cargo metadata` document, as messages, and the crates' layers."""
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
    layer_of, folder_of = {}, {}
    for pid in members:
        p = pkgs[pid]
        layer = ((p.get("metadata") or {}).get("pbt") or {}).get("layer")
        folder = pathlib.PurePosixPath(p["manifest_path"]).parent
        try:
            folder = str(folder.relative_to(root))
        except ValueError:
            folder = str(folder)
        folder_of[p["name"]] = folder
        if layer not in LAYERS:
            errors.append(f"{p['name']}: [package.metadata.pbt] layer = {layer!r} is not one of "
                          f"{', '.join(LAYERS)}")
            continue
        layer_of[p["name"]] = layer
        home = LAYERS[layer][1]
        if not (folder == home or folder.startswith(home + "/")):
            errors.append(f"{p['name']}: layer {layer} lives in {home}/, not {folder}/")
        if expected_name(folder) != p["name"]:
            errors.append(f"{p['name']}: the folder {folder}/ names package {expected_name(folder)}")

    for pid in sorted(members, key=lambda i: pkgs[i]["name"]):
        name = pkgs[pid]["name"]
        if name not in layer_of:
            continue
        layer = layer_of[name]
        rank = LAYERS[layer][0]
        direct = {pkgs[d]["name"] for d in deps.get(pid, [])}
        for d in sorted(direct & set(layer_of)):
            if LAYERS[layer_of[d]][0] > rank:
                errors.append(f"{name} ({layer}) depends on {d} ({layer_of[d]}): an upward edge")
        if layer == "plugin":
            extra = sorted(d for d in direct & set(layer_of)
                           if layer_of[d] not in PLUGIN_ALLOWED_LAYERS
                           and d not in PLUGIN_ALLOWED_CRATES)
            if extra:
                errors.append(f"{name}: a plugin depends on the plugin SDK, the device codecs and "
                              f"the math libraries only, not {extra}")
        every = {pkgs[d]["name"] for d in closure(pid)}
        forbidden = FORBIDDEN_BY_LAYER.get(layer, set()) | FORBIDDEN_BY_CRATE.get(name, set())
        for bad in sorted(forbidden & every):
            errors.append(f"{name} must not depend on {bad} (directly or transitively)")
        if name != "pbt-logger":
            for bad in sorted(ONLY_LOGGER_HAS & every):
                errors.append(f"{name} depends on {bad}: only pbt-logger may")
    return errors, layer_of, folder_of


def table_rows(text, header):
    """Rows (lists of cells) of the markdown table whose header row starts with `header`."""
    rows, inside = [], False
    for line in text.splitlines():
        if line.startswith("|") and line.replace(" ", "").startswith("|" + header):
            inside = True
            continue
        if inside:
            if not line.startswith("|"):
                break
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if set("".join(cells)) <= set("-: "):
                continue
            rows.append(cells)
    return rows


def check_docs(layer_of, folder_of, architecture, readme):
    """The crate tables of ARCHITECTURE.md and README.md against the crates' metadata."""
    errors = []
    seen = {}
    for cells in table_rows(architecture, "layer|crate|folder|"):
        if len(cells) < 3:
            continue
        layer, crate, folder = (c.strip("`") for c in cells[:3])
        seen[crate] = (layer, folder.rstrip("/"))
    for name in sorted(layer_of):
        if name not in seen:
            errors.append(f"ARCHITECTURE.md: no row for {name}")
            continue
        layer, folder = seen[name]
        if layer != layer_of[name]:
            errors.append(f"ARCHITECTURE.md: {name} is in layer {layer}, its Cargo.toml says "
                          f"{layer_of[name]}")
        if folder != folder_of[name]:
            errors.append(f"ARCHITECTURE.md: {name} is in {folder_of[name]}, not {folder}")
    for name in sorted(set(seen) - set(layer_of)):
        errors.append(f"ARCHITECTURE.md: {name} is not a workspace crate")
    layout = " ".join(c for row in table_rows(readme, "path|what|") for c in row)
    for name in sorted(layer_of):
        if f"`{folder_of[name]}`" not in layout and f"`{folder_of[name]}/`" not in layout:
            errors.append(f"README.md: the layout table does not list {folder_of[name]}")
    return errors


def fake_metadata(crates, edges):
    """A minimal `cargo metadata` document. `crates` maps name -> (layer, folder); `edges` are
    (from, to) names; names not in `crates` are external."""
    names = sorted(set(crates) | {n for e in edges for n in e})
    pkgs = []
    for n in names:
        layer, folder = crates.get(n, (None, f"ext/{n}"))
        pkgs.append({"id": n, "name": n, "manifest_path": f"/ws/{folder}/Cargo.toml",
                     "metadata": {"pbt": {"layer": layer}} if layer else None})
    return {
        "packages": pkgs,
        "workspace_members": sorted(crates),
        "resolve": {"nodes": [
            {"id": n, "deps": [{"pkg": b, "dep_kinds": [{"kind": None}]} for a, b in edges if a == n]}
            for n in names
        ]},
    }


def self_test():
    """The checker itself must catch what it is for."""
    base = {
        "pbt-model": ("model", "crates/core/model"),
        "pbt-kinematics": ("math", "crates/core/kinematics"),
        "pbt-ipc": ("ipc", "crates/ipc/ipc"),
        "pbt-logger": ("node", "crates/nodes/logger"),
        "pbt-plugin-sim": ("plugin", "plugins/sim"),
        "pbt-cli": ("app", "crates/apps/cli"),
    }
    cases = [
        ("clean graph", {}, [("pbt-kinematics", "pbt-model"), ("pbt-model", "nalgebra"),
                             ("pbt-logger", "rerun"), ("pbt-cli", "pbt-ipc")], 0),
        ("upward edge math -> ipc", {}, [("pbt-kinematics", "pbt-ipc")], 1),
        ("upward edge model -> app", {}, [("pbt-model", "pbt-cli")], 1),
        ("math reaches iceoryx2 transitively", {}, [("pbt-kinematics", "libc"), ("libc", "iceoryx2")], 1),
        ("rerun outside the logger", {}, [("pbt-cli", "pbt-model"), ("pbt-model", "rerun")], 3),
        ("plugin on ipc", {}, [("pbt-plugin-sim", "pbt-ipc")], 1),
        ("no layer", {"pbt-mystery": (None, "crates/core/mystery")}, [], 1),
        ("folder != name", {"pbt-thing": ("math", "crates/core/other")}, [], 1),
        ("wrong floor", {"pbt-dynamics": ("math", "crates/nodes/dynamics")}, [], 1),
    ]
    failed = 0
    for what, extra, edges, want in cases:
        crates = dict(base)
        crates.update(extra)
        got, _, _ = check(fake_metadata(crates, edges), "/ws")
        if len(got) != want:
            failed += 1
            print(f"self-test: {what}: expected {want} violation(s), got {got}", file=sys.stderr)
    arch = "| layer | crate | folder | job |\n|---|---|---|---|\n| math | `pbt-kinematics` | `crates/core/kinematics` | FK |\n"
    readme = "| path | what |\n|---|---|\n| `crates/core/kinematics` | FK |\n"
    layers, folders = {"pbt-kinematics": "math"}, {"pbt-kinematics": "crates/core/kinematics"}
    if check_docs(layers, folders, arch, readme):
        failed += 1
        print("self-test: doc tables that agree were refused", file=sys.stderr)
    if len(check_docs({"pbt-kinematics": "ipc"}, folders, arch, readme)) != 1:
        failed += 1
        print("self-test: a doc table with the wrong layer passed", file=sys.stderr)
    print(f"check-layers self-test: {len(cases) + 2 - failed} passed, {failed} failed")
    return failed == 0


def main():
    if not self_test():
        return 1
    root = pathlib.Path(__file__).resolve().parents[2]
    meta = json.loads(subprocess.check_output(
        ["cargo", "metadata", "--format-version", "1"], text=True, cwd=root))
    errors, layer_of, folder_of = check(meta, str(root))
    errors += check_docs(layer_of, folder_of, (root / "ARCHITECTURE.md").read_text(),
                         (root / "README.md").read_text())
    for e in errors:
        print(f"check-layers: {e}", file=sys.stderr)
    print(f"check-layers: {len(layer_of)} crates checked, {len(errors)} violation(s)")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
