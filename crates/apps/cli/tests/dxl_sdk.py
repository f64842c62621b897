#!/usr/bin/env python3
"""ROBOTIS' official Dynamixel SDK (dynamixel-sdk 4.1.0) against `pbt dxl sim` on a
pseudo-terminal, as it would talk to servos on a U2D2: ping, model number, present position,
torque enable, goal position (and the servo moving there), GroupSyncWrite and GroupSyncRead,
an error status. Prints one JSON object of what it saw.

    dxl_sdk.py PORT
"""
import json
import sys
import time

from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler


def main(port_name):
    port = PortHandler(port_name)
    if not port.openPort() or not port.setBaudRate(57600):
        sys.exit(f"cannot open {port_name}")
    ph = PacketHandler(2.0)
    out = {}
    model, res, err = ph.ping(port, 1)
    out["ping"] = [model, res, err]
    out["model_number"] = list(ph.read2ByteTxRx(port, 1, 0))
    out["present"] = list(ph.read4ByteTxRx(port, 1, 132))
    out["torque"] = list(ph.write1ByteTxRx(port, 1, 64, 1))
    out["goal"] = list(ph.write4ByteTxRx(port, 1, 116, 3000))
    deadline = time.time() + 10
    while time.time() < deadline:
        pos, res, err = ph.read4ByteTxRx(port, 1, 132)
        if res == COMM_SUCCESS and pos == 3000:
            break
        time.sleep(0.01)
    out["reached"] = [pos, res, err]
    # Past Max Position Limit (4095): a data limit error (0x06).
    out["too_far"] = list(ph.write4ByteTxRx(port, 1, 116, 5000))
    # Both servos at once.
    ph.write1ByteTxRx(port, 2, 64, 1)
    sw = GroupSyncWrite(port, ph, 116, 4)
    sw.addParam(1, list((1500).to_bytes(4, "little")))
    sw.addParam(2, list((2500).to_bytes(4, "little")))
    out["sync_write"] = sw.txPacket()
    sr = GroupSyncRead(port, ph, 132, 4)
    sr.addParam(1)
    sr.addParam(2)
    deadline = time.time() + 10
    while time.time() < deadline:
        res = sr.txRxPacket()
        got = [sr.getData(1, 132, 4), sr.getData(2, 132, 4)]
        if res == COMM_SUCCESS and got == [1500, 2500]:
            break
        time.sleep(0.01)
    out["sync_read"] = [res] + got
    port.closePort()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
