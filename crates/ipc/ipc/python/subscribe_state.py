#!/usr/bin/env python3
"""Subscribe to a pbt module's state from Python, through iceoryx2 shared memory.

The Rust side publishes `pbt_msgs::ModuleState` on `pbt/<arm>/module/<k>/state`. This script
mirrors that `#[repr(C)]` struct with `ctypes` and receives the very same samples zero-copy.

Requirements: the iceoryx2 Python package of the same version as the Rust crate::

    pip install iceoryx2==0.10.0

Run (with a pbt node publishing, e.g. `pbt-ipc-testnode --namespace demo publish-state --module 2`)::

    python3 crates/ipc/ipc/python/subscribe_state.py --namespace demo --module 2 --count 5

Each sample is printed as one JSON line. Three things must match the Rust side exactly:

1. The layout: `ModuleState` below has the same fields, types and order as
   `crates/ipc/msgs/src/module.rs` (all padding is explicit, so ctypes' natural alignment matches
   `#[repr(C)]`); its size is asserted against `pbt_msgs::LAYOUTS` (304 bytes).
2. The type name: `type_name()` returns the Rust `#[type_name]`, `pbt::ModuleState.v1`. A
   mismatch (for instance after the Rust side bumped the message version) makes iceoryx2 refuse
   the connection instead of handing out garbage.
3. The domain: every shared-memory file of an arm starts with `iox2_pbt_<arm>_`
   (`pbt_msgs::Namespace::domain`), so the iceoryx2 config must use that prefix, and the arm's
   node and service files live in its private root `/tmp/pbt-<uid>/<arm>/` (`$PBT_IPC_ROOT/<arm>/`
   when set; `pbt_ipc::arm_root`), so the config must use that root too.
"""

import argparse
import ctypes
import json
import os
import sys
import time

import iceoryx2 as iox2

MAX_MOTORS = 6  # pbt_msgs::MAX_MOTORS
MODULE_STATE_SIZE = 304  # pbt_msgs::LAYOUTS, "pbt::ModuleState.v1"


class Header(ctypes.Structure):
    """pbt_msgs::Header: per-publisher sequence number (from 1), CLOCK_MONOTONIC stamp [ns]."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
    ]


class MotorState(ctypes.Structure):
    """pbt_msgs::MotorState."""

    _fields_ = [
        ("position_rad", ctypes.c_double),
        ("velocity_rad_s", ctypes.c_double),
        ("current_a", ctypes.c_float),
        ("temperature_c", ctypes.c_float),
        ("fault_flags", ctypes.c_uint32),
        ("pad0", ctypes.c_uint32),
    ]


class ModuleState(ctypes.Structure):
    """pbt_msgs::ModuleState (version 1)."""

    _fields_ = [
        ("header", Header),
        ("module", ctypes.c_uint16),
        ("n_motors", ctypes.c_uint8),
        ("mode", ctypes.c_uint8),  # 0 = prismatic, 1 = bending
        ("clutch", ctypes.c_uint8),  # 0 released, 1 engaged, 2 moving, 3 unknown
        ("pad0", ctypes.c_uint8 * 3),
        ("phi_rad", ctypes.c_double),
        ("theta_rad", ctypes.c_double),
        ("phi_rate_rad_s", ctypes.c_double),
        ("theta_rate_rad_s", ctypes.c_double),
        ("motors", MotorState * MAX_MOTORS),
        ("fault_flags", ctypes.c_uint32),
        ("pad1", ctypes.c_uint32),
        ("fault_text", ctypes.c_uint8 * 48),  # UTF-8, zero-padded
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name; must equal the Rust `#[type_name]`."""
        return "pbt::ModuleState.v1"

    def to_dict(self) -> dict:
        """The sample as plain Python values (motor list cut to `n_motors`)."""
        text = bytes(self.fault_text).split(b"\0", 1)[0].decode("utf-8", "replace")
        return {
            "sequence": self.header.sequence,
            "stamp_ns": self.header.stamp_ns,
            "module": self.module,
            "mode": "B" if self.mode == 1 else "P",
            "clutch": self.clutch,
            "phi_rad": self.phi_rad,
            "theta_rad": self.theta_rad,
            "phi_rate_rad_s": self.phi_rate_rad_s,
            "theta_rate_rad_s": self.theta_rate_rad_s,
            "motors": [
                {
                    "position_rad": m.position_rad,
                    "velocity_rad_s": m.velocity_rad_s,
                    "current_a": m.current_a,
                    "temperature_c": m.temperature_c,
                    "fault_flags": m.fault_flags,
                }
                for m in self.motors[: min(self.n_motors, MAX_MOTORS)]
            ],
            "fault_flags": self.fault_flags,
            "fault_text": text,
        }


assert ctypes.sizeof(ModuleState) == MODULE_STATE_SIZE, ctypes.sizeof(ModuleState)
assert ctypes.alignment(ModuleState) == 8


def arm_root(arm: str) -> str:
    """The arm's private iceoryx2 root, as `pbt_ipc::arm_root` makes it (0700, ours)."""
    base = os.environ.get("PBT_IPC_ROOT") or f"/tmp/pbt-{os.geteuid()}"
    root = os.path.join(base, arm)
    for d in (base, root):
        os.makedirs(d, mode=0o700, exist_ok=True)
        st = os.lstat(d)
        if st.st_uid != os.geteuid() or st.st_mode & 0o077:
            sys.exit(f"unsafe iceoryx2 root {d}: owner {st.st_uid}, mode {st.st_mode & 0o7777:04o}")
    return root + "/"


def arm_config(arm: str):
    """The iceoryx2 config of an arm: defaults with the arm's domain prefix and private root."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"iox2_pbt_{arm}_")
    config.global_cfg.root_path = iox2.Path.new(arm_root(arm))
    return config


def open_subscriber(node, service: str, timeout_s: float):
    """Opens the state service, waiting for the Rust side to create it."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            svc = (
                node.service_builder(iox2.ServiceName.new(service))
                .publish_subscribe(ModuleState)
                .open()
            )
            return svc.subscriber_builder().create()
        except iox2.PublishSubscribeOpenError as e:
            if time.monotonic() > deadline:
                raise SystemExit(f"cannot open {service}: {e}")
            time.sleep(0.05)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", required=True, help="arm namespace (pbt/<arm>/...)")
    parser.add_argument("--module", type=int, default=1, help="module number k, from 1")
    parser.add_argument("--count", type=int, default=5, help="samples to print")
    parser.add_argument("--timeout", type=float, default=10.0, help="give up after [s]")
    args = parser.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    node = (
        iox2.NodeBuilder.new()
        .config(arm_config(args.namespace))
        .create(iox2.ServiceType.Ipc)
    )
    service = f"pbt/{args.namespace}/module/{args.module}/state"
    subscriber = open_subscriber(node, service, args.timeout)

    deadline = time.monotonic() + args.timeout
    printed = 0
    while printed < args.count:
        sample = subscriber.receive()
        if sample is None:
            if time.monotonic() > deadline:
                print(f"timeout after {printed} samples", file=sys.stderr)
                return 1
            node.wait(iox2.Duration.from_millis(1))
            continue
        state = sample.payload().contents
        print(json.dumps(state.to_dict()), flush=True)
        printed += 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
