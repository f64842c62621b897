#!/usr/bin/env python3
"""pin_ref.py - Pinocchio as an independent correctness reference for pbt.

Tests in the project start this script, write JSON requests to its stdin (one
per line) and read one JSON answer per line from its stdout. The answers come
from Pinocchio (`pip install pin`), so the project's own kinematics and
dynamics can be checked against a third-party implementation.

The robot is always a fixed-base model built from a URDF file; masses,
inertias and payloads come from that URDF only. Models are cached by path
(reloaded if the file changes).

Requests (any request may carry "id", which is echoed back):
  {"cmd":"fk","urdf":P,"q":[..],"frames":[link,..]}
      -> {"frames":{link:[[4x4 rows]]},"nq":n,"nv":n,"joint_names":[..]}
  {"cmd":"rnea","urdf":P,"q":..,"v":..,"a":..,"gravity":[0,0,-9.81]} -> {"tau":[..]}
  {"cmd":"aba","urdf":P,"q":..,"v":..,"tau":..,"gravity":..}       -> {"a":[..]}
  {"cmd":"crba","urdf":P,"q":..}                                  -> {"M":[[..]]}  (full, symmetric)
  {"cmd":"gravity","urdf":P,"q":..,"gravity":..}                  -> {"g":[..]}
  {"cmd":"frame_jacobian","urdf":P,"q":..,"frame":link}
      -> {"J":[[..] x6]}  6 x nv, LOCAL_WORLD_ALIGNED, rows = (vx,vy,vz,wx,wy,wz)
  {"cmd":"energy","urdf":P,"q":..,"v":..,"gravity":..}  -> {"kinetic":..,"potential":..}
  {"cmd":"info","urdf":P} -> {"nq","nv","joint_names","frames"}
"gravity" defaults to [0,0,-9.81]. Every answer also carries "nq", "nv" and
"joint_names" (movable joints, in Pinocchio's q order). A bad request gives
{"error":"message"} on its line; the script never stops on one.
"""
import json
import os
import sys

import numpy as np
import pinocchio as pin

_CACHE = {}  # realpath -> (mtime, model, data)


def load(path):
    if not isinstance(path, str):
        raise ValueError("'urdf' must be a path string")
    real = os.path.realpath(path)
    if not os.path.isfile(real):
        raise ValueError(f"URDF not found: {path}")
    mtime = os.path.getmtime(real)
    hit = _CACHE.get(real)
    if hit is None or hit[0] != mtime:
        model = pin.buildModelFromUrdf(real)
        hit = (mtime, model, model.createData())
        _CACHE[real] = hit
    return hit[1], hit[2]


def vec(req, key, n, default=None):
    if key not in req:
        if default is not None:
            return np.array(default, dtype=float)
        raise ValueError(f"missing '{key}'")
    x = np.asarray(req[key], dtype=float)
    if x.shape != (n,):
        raise ValueError(f"'{key}' must have {n} numbers, got shape {list(x.shape)}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"'{key}' must be finite")
    return x


def frame_id(model, name):
    if not isinstance(name, str) or not model.existFrame(name, pin.FrameType.BODY):
        raise ValueError(f"no link (BODY frame) named {name!r}")
    return model.getFrameId(name, pin.FrameType.BODY)


def handle(req):
    if not isinstance(req, dict):
        raise ValueError("request must be a JSON object")
    cmd = req.get("cmd")
    model, data = load(req.get("urdf"))
    nq, nv = model.nq, model.nv
    model.gravity.linear = vec(req, "gravity", 3, default=[0.0, 0.0, -9.81])
    out = {"nq": nq, "nv": nv, "joint_names": list(model.names)[1:]}

    if cmd == "info":
        out["frames"] = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    elif cmd == "fk":
        q = vec(req, "q", nq)
        names = req.get("frames", [])
        if not isinstance(names, list):
            raise ValueError("'frames' must be a list of link names")
        ids = [frame_id(model, n) for n in names]
        pin.framesForwardKinematics(model, data, q)
        out["frames"] = {n: data.oMf[i].homogeneous.tolist() for n, i in zip(names, ids)}
    elif cmd == "rnea":
        out["tau"] = pin.rnea(model, data, vec(req, "q", nq), vec(req, "v", nv),
                              vec(req, "a", nv)).tolist()
    elif cmd == "aba":
        out["a"] = pin.aba(model, data, vec(req, "q", nq), vec(req, "v", nv),
                           vec(req, "tau", nv)).tolist()
    elif cmd == "crba":
        m = np.array(pin.crba(model, data, vec(req, "q", nq)))
        out["M"] = (np.triu(m) + np.triu(m, 1).T).tolist()  # Pinocchio may fill only the upper part
    elif cmd == "gravity":
        out["g"] = pin.computeGeneralizedGravity(model, data, vec(req, "q", nq)).tolist()
    elif cmd == "frame_jacobian":
        fid = frame_id(model, req.get("frame"))
        out["J"] = pin.computeFrameJacobian(model, data, vec(req, "q", nq), fid,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).tolist()
    elif cmd == "energy":
        q, v = vec(req, "q", nq), vec(req, "v", nv)
        out["kinetic"] = float(pin.computeKineticEnergy(model, data, q, v))
        out["potential"] = float(pin.computePotentialEnergy(model, data, q))
    else:
        raise ValueError(f"unknown cmd {cmd!r}")
    return out


def main():
    for line in sys.stdin:
        if not line.strip():
            continue
        req = None
        try:
            req = json.loads(line)
            out = handle(req)
        except Exception as e:  # one bad request must not end the session
            out = {"error": f"{type(e).__name__}: {e}"}
        if isinstance(req, dict) and "id" in req:
            out["id"] = req["id"]
        try:
            text = json.dumps(out, allow_nan=False)
        except ValueError:
            err = {"error": "non-finite result"}
            if "id" in out:
                err["id"] = out["id"]
            text = json.dumps(err)
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
