#!/usr/bin/env python3
"""Independent reference for `pbt workspace`: the conventions' workspace statistics
(shared/CONVENTIONS.md, "Reproducible sampling" and "Reference scenes") written from the text
alone, in NumPy, sharing no code with the Rust crates.

Everything is restated here from the conventions: unit sizes, the UR5 DH table, the scenes' boxes
and regions, the capsule pieces, the ranges, SplitMix64. Distances are exact: the squared
segment-box distance is a convex piecewise quadratic in the segment parameter; it is minimised
piece by piece between the points where a coordinate crosses a face (a different method from
the Rust crate's). The Jacobian is built column by column from the conventions' formulas.

    workspace_ref.py --scene tunnel --modes PP,PB,BP,BB --samples 30000 [--seed 20240607]
    workspace_ref.py --scene cavity_open --arm ur5 --modes B,host [--focused over_gap]

prints the same JSON as `pbt workspace --json` ({"results": [...]}).
"""
import argparse
import json
import sys

import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)

# size: (l, t, radius)
LARGE = (0.16, 0.06, 0.04)
MEDIUM = (0.10, 0.05, 0.03)
SMALL = (0.05, 0.03, 0.02)
THETA_B = 2.0
UR5_D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
UR5_A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
UR5_ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]
UR5_R = [0.060, 0.050, 0.040, 0.040, 0.040, 0.035]
INF = np.inf


def box(lo, hi):
    return (np.array(lo, float), np.array(hi, float))


HOLLOW = [
    box([0.35, -0.15, -0.065], [0.36, 0.15, 0.20]),
    box([0.35, -0.15, 0.19], [0.60, 0.15, 0.20]),
    box([0.35, -0.15, -0.065], [0.60, -0.14, 0.20]),
    box([0.35, 0.14, -0.065], [0.60, 0.15, 0.20]),
]
CAVITY_FLOOR = box([-2, -2, -0.5], [2, 2, -0.065])
CAVITY = {"cavity": [box([0.36, -0.14, -0.065], [0.60, 0.14, 0.19])]}
SCENES = {
    "free": ([], {}),
    "tunnel": (
        [
            box([-1, -1, -0.5], [1, 1, -0.035]),
            box([-1, 0.08, -0.035], [1, 0.5, 0.7]),
            box([-1, -0.5, -0.035], [1, -0.08, 0.7]),
            box([-1, -0.5, 0.50], [1, 0.5, 0.7]),
        ],
        {
            "deep": [box([0.25, -INF, -INF], [INF, INF, INF]), box([-INF, -INF, -INF], [-0.25, INF, INF])],
            "passage": [box([-0.05, -INF, 0.40], [0.05, INF, INF])],
        },
    ),
    "table": (
        [
            box([-1, -1, -0.5], [1, 1, -0.035]),
            box([0.18, -0.25, -0.035], [0.24, 0.25, 0.30]),
            box([-0.30, 0.12, -0.035], [-0.12, 0.30, 0.22]),
            box([-0.06, -0.30, -0.035], [0.06, -0.18, 0.40]),
            box([-0.35, -0.35, 0.55], [0.05, 0.35, 0.60]),
        ],
        {
            "beyond wall": [box([0.24, -0.25, -0.035], [INF, 0.25, INF])],
            "beyond wall, low": [box([0.24, -0.25, -0.035], [INF, 0.25, 0.40])],
        },
    ),
    "cavity_open": ([CAVITY_FLOOR] + HOLLOW, CAVITY),
    "cavity_compact": ([CAVITY_FLOOR] + HOLLOW + [box([0.66, -0.5, -0.065], [0.71, 0.5, 0.20])], CAVITY),
}
NOMINAL = {
    "over_gap": [0.1741, -1.9739, -1.5817, -1.1568, 1.5708, 0],
    "over_gap_tilted": [0.1617, -2.066, -1.3434, -1.6479, 1.6259, 0],
    "into_mouth": [0.1681, -2.3055, -1.2559, -2.7218, 1.7389, 0],
}
SPREAD = [0.1, 0.1, 0.1, 0.2, 0.2, np.pi]


def uniforms(seed, count):
    """u_k for k = 1..count: SplitMix64 outputs, (x >> 11) * 2^-53."""
    k = np.arange(1, count + 1, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + k * GOLDEN
        z = (z ^ (z >> np.uint64(30))) * M1
        z = (z ^ (z >> np.uint64(27))) * M2
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


# --- rigid transforms on stacks of N frames: R (N,3,3), p (N,3) ----------------------------
def rot_z(R, a):
    c, s = np.cos(a), np.sin(a)
    x, y = R[:, :, 0].copy(), R[:, :, 1].copy()
    R[:, :, 0] = x * c[:, None] + y * s[:, None]
    R[:, :, 1] = -x * s[:, None] + y * c[:, None]


def rot_y(R, a):
    c, s = np.cos(a), np.sin(a)
    x, z = R[:, :, 0].copy(), R[:, :, 2].copy()
    R[:, :, 0] = x * c[:, None] - z * s[:, None]
    R[:, :, 2] = x * s[:, None] + z * c[:, None]


def rot_x(R, a):
    c, s = np.cos(a), np.sin(a)
    y, z = R[:, :, 1].copy(), R[:, :, 2].copy()
    R[:, :, 1] = y * c[:, None] + z * s[:, None]
    R[:, :, 2] = -y * s[:, None] + z * c[:, None]


def move(R, p, axis, d):
    return p + R[:, :, axis] * np.asarray(d, float).reshape(-1, 1)


def chain(q, units, modes, host, tool):
    """Pieces [(a, b, r)], the tool point, and the Jacobian columns' data."""
    n = q.shape[0]
    R = np.tile(np.eye(3), (n, 1, 1))
    p = np.zeros((n, 3))
    pieces, joints = [], []  # joints: ("rev", origin, axis) or ("lin", axis * rate)
    j = 0
    if host:
        for k in range(6):
            joints.append(("rev", p.copy(), R[:, :, 2].copy()))
            start = p.copy()
            rot_z(R, q[:, j])
            p = move(R, p, 2, UR5_D[k])
            p = move(R, p, 0, UR5_A[k])
            rot_x(R, np.full(n, UR5_ALPHA[k]))
            pieces.append((start, p.copy(), UR5_R[k]))
            j += 1
    for (l, t, r), m in zip(units, modes):
        phi, th = q[:, j], q[:, j + 1]
        joints.append(("rev", p.copy(), R[:, :, 2].copy()))
        base = p.copy()
        rot_z(R, phi)
        p = move(R, p, 2, t)
        pieces.append((base, p.copy(), r))
        top = p.copy()
        if m == "P":
            h = l * np.cos(th / 2)
            joints.append(("lin", R[:, :, 2] * (-l * np.sin(th / 2))[:, None]))
            mid = move(R, p, 2, h)
            p = move(R, p, 2, 2 * h)
        else:
            mid = move(R, p, 2, l)
            joints.append(("rev", mid.copy(), R[:, :, 1].copy()))
            rot_y(R, th)
            p = move(R, mid, 2, l)
        pieces.append((top, mid, r))
        pieces.append((mid, p.copy(), r))
        j += 2
    if tool:
        end = p.copy()
        p = move(R, p, 2, tool)
        pieces.append((end, p.copy(), units[-1][2]))
    return pieces, p, joints


def manipulability(tip, joints):
    cols = []
    for jt in joints:
        if jt[0] == "rev":
            cols.append(np.cross(jt[2], tip - jt[1]))
        else:
            cols.append(jt[1])
    J = np.stack(cols, axis=2)  # (N, 3, n)
    d = np.linalg.det(J @ np.transpose(J, (0, 2, 1)))
    return np.sqrt(np.maximum(d, 0.0))


def seg_box_dist_sq(a, b, lo, hi):
    """Exact squared distance between segments a→b (N,3) and the box [lo, hi]."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        cuts = np.concatenate([(lo - a) / d, (hi - a) / d], axis=1)
    cuts = np.where(np.isfinite(cuts), np.clip(cuts, 0.0, 1.0), 0.0)
    ts = np.sort(np.concatenate([np.zeros((a.shape[0], 1)), np.ones((a.shape[0], 1)), cuts], axis=1), axis=1)

    def f(t):
        x = a + t[:, None] * d
        e = x - np.clip(x, lo, hi)
        return np.sum(e * e, axis=1)

    best = np.minimum(f(ts[:, 0]), f(ts[:, -1]))
    for i in range(ts.shape[1] - 1):
        t0, t1 = ts[:, i], ts[:, i + 1]
        tm = 0.5 * (t0 + t1)
        x = a + tm[:, None] * d
        below, above = x < lo, x > hi
        bound = np.where(below, lo, np.where(above, hi, 0.0))
        active = below | above
        e = np.where(active, a - bound, 0.0)
        dd = np.where(active, d, 0.0)
        num = -np.sum(e * dd, axis=1)
        den = np.sum(dd * dd, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tstar = np.where(den > 0, num / den, tm)
        tstar = np.clip(tstar, t0, t1)
        best = np.minimum(best, np.minimum(f(tstar), f(t1)))
    return best


def analyse(scene, arm, subject, samples, seed, focused):
    boxes, regions = SCENES[scene]
    if arm == "two":
        units, host, tool, radius = [LARGE, MEDIUM], False, 0.0, 0.03
    else:
        units, host, tool, radius = [SMALL], True, 0.0, None
    host_alone = subject == "host"
    n = 6 if host_alone else 6 * host + 2 * len(units)
    lo, hi = [], []
    if host:
        lo += [-np.pi] * 6
        hi += [np.pi] * 6
    if not host_alone:
        for m in subject:
            lo += [-np.pi, 0.0 if m == "P" else -THETA_B]
            hi += [np.pi, np.pi if m == "P" else THETA_B]
    lo, hi = np.array(lo), np.array(hi)
    if focused:
        q0 = np.array(NOMINAL[focused])
        lo[:6], hi[:6] = q0 - SPREAD, q0 + SPREAD
    u = uniforms(seed, samples * n).reshape(samples, n)
    q = lo + (hi - lo) * u
    if host_alone:
        pieces, tip, joints = chain(q, [], "", True, 0.0)
    else:
        unit_dims = [(l, t, radius if radius else r) for (l, t, r) in units]
        pieces, tip, joints = chain(q, unit_dims, subject, host, tool)
    hit = np.zeros(samples, bool)
    for a, b, r in pieces:
        for blo, bhi in boxes:
            hit |= seg_box_dist_sq(a, b, blo, bhi) <= r * r
    free = ~hit
    pts = tip[free]
    w = manipulability(tip, joints)[free]
    vox = {tuple(v) for v in np.floor(pts / 0.02).astype(np.int64).tolist()}
    sizes, seen = [], set()
    for v in vox:
        if v in seen:
            continue
        seen.add(v)
        stack, size = [v], 0
        while stack:
            c = stack.pop()
            size += 1
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for dz in (-1, 0, 1):
                        nb = (c[0] + dx, c[1] + dy, c[2] + dz)
                        if nb in vox and nb not in seen:
                            seen.add(nb)
                            stack.append(nb)
        sizes.append(size)
    counts = {}
    for name, rboxes in regions.items():
        inside = np.zeros(len(pts), bool)
        for rlo, rhi in rboxes:
            inside |= np.all((pts >= rlo) & (pts <= rhi), axis=1)
        counts[name] = int(inside.sum())
    hist = np.minimum(np.floor(w / 0.001).astype(np.int64), 11)
    return {
        "scene": scene,
        "mode": subject,
        "n_samples": samples,
        "n_free": int(free.sum()),
        "voxels": len(vox),
        "components": len(sizes),
        "largest_component": max(sizes) if sizes else 0,
        "regions": counts,
        "w_hist": np.bincount(hist, minlength=12).tolist(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="free")
    ap.add_argument("--arm", choices=["two", "ur5"], default="two",
                    help="two: large + medium, no tool, r = 0.03; ur5: UR5 + one small unit")
    ap.add_argument("--modes", default="PP,PB,BP,BB")
    ap.add_argument("--samples", type=int, default=30000)
    ap.add_argument("--seed", type=int, default=20240607)
    ap.add_argument("--focused", choices=sorted(NOMINAL))
    a = ap.parse_args()
    results = [analyse(s, a.arm, m, a.samples, a.seed, a.focused)
               for s in a.scene.split(",") for m in a.modes.split(",")]
    json.dump({"results": results}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
