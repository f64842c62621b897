#!/usr/bin/env python3
"""Emulates a virtual machine's stolen time: on every CPU a SCHED_FIFO 99 process spins for
STALL_MS out of every PERIOD_MS, freezing everything else on the machine (the kernel's RT
throttling still leaves 5 % of each second). Needs root (or CAP_SYS_NICE).

    python3 tools/stall/stall.py STALL_MS PERIOD_MS SECONDS    # e.g. 120 700 40
"""
import multiprocessing as mp
import os
import sys
import time


def hog(cpu: int, stall_ms: float, period_ms: float, seconds: float) -> None:
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
    end = time.monotonic() + seconds
    slot = time.monotonic()
    while time.monotonic() < end:
        slot += period_ms / 1e3
        stop = time.monotonic() + stall_ms / 1e3
        while time.monotonic() < stop:
            pass
        rest = slot - time.monotonic()
        if rest > 0:
            time.sleep(rest)


def main() -> None:
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    stall_ms, period_ms, seconds = (float(a) for a in sys.argv[1:])
    procs = [
        mp.Process(target=hog, args=(c, stall_ms, period_ms, seconds))
        for c in sorted(os.sched_getaffinity(0))
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join()


if __name__ == "__main__":
    main()
