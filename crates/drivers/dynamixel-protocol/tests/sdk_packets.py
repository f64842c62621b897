#!/usr/bin/env python3
"""Runs ROBOTIS' official Dynamixel SDK (`dynamixel-sdk` 4.1.0, Protocol 2.0) against a port that
records what the SDK sends and answers with the status packets our codec encoded: what it
sends is compared with our encoder by the Rust test, what it makes of our answers is printed.

    sdk_packets.py < replies.json     # {"ping": "HEX", "read": "HEX", …}

Prints one JSON object: per operation, the bytes the SDK sent ("tx", hex) and what it parsed.
"""
import json
import sys

from dynamixel_sdk import (GroupBulkRead, GroupBulkWrite, GroupSyncRead, GroupSyncWrite,
                           PacketHandler)


class Port:
    """The SDK's PortHandler interface, on memory: records writes, serves queued replies."""

    def __init__(self, replies=b""):
        self.is_using = False
        self.sent = bytearray()
        self.rx = bytearray(replies)

    def clearPort(self):
        pass

    def writePort(self, packet):
        self.sent += bytes(packet)
        return len(packet)

    def readPort(self, length):
        out = bytes(self.rx[:length])
        del self.rx[:length]
        return list(out)

    def setPacketTimeout(self, n):
        pass

    def setPacketTimeoutMillis(self, ms):
        pass

    def isPacketTimeout(self):
        return len(self.rx) == 0

    def getBaudRate(self):
        return 1_000_000


def main():
    replies = {k: bytes.fromhex(v) for k, v in json.load(sys.stdin).items()}
    ph = PacketHandler(2.0)
    out = {}

    def run(name, f):
        port = Port(replies.get(name, b""))
        result = f(port)
        out[name] = {"tx": port.sent.hex(), "result": result}

    run("ping", lambda p: list(ph.ping(p, 1)))
    run("read", lambda p: list(ph.read4ByteTxRx(p, 1, 132)))
    run("read_stuffed", lambda p: list(ph.read4ByteTxRx(p, 1, 132)))
    run("write", lambda p: list(ph.write4ByteTxRx(p, 1, 116, 3000)))
    run("torque", lambda p: ph.write1ByteTxOnly(p, 1, 64, 1))
    run("stuffed", lambda p: ph.writeTxOnly(p, 1, 116, 4, [0xFF, 0xFF, 0xFD, 0x00]))
    run("reg_write", lambda p: ph.regWriteTxOnly(p, 3, 104, 4, [0x10, 0x00, 0x00, 0x00]))
    run("action", lambda p: ph.action(p, 0xFE))
    run("reboot", lambda p: list(ph.reboot(p, 1)))
    run("factory_reset", lambda p: list(ph.factoryReset(p, 1, 0x01)))

    def sync_write(p):
        g = GroupSyncWrite(p, ph, 116, 4)
        g.addParam(1, [0x00, 0x08, 0x00, 0x00])
        g.addParam(2, [0xFF, 0xFF, 0xFD, 0x00])
        return g.txPacket()

    run("sync_write", sync_write)

    def sync_read(p):
        g = GroupSyncRead(p, ph, 132, 4)
        g.addParam(1)
        g.addParam(2)
        r = g.txRxPacket()
        return [r, g.getData(1, 132, 4), g.getData(2, 132, 4)]

    run("sync_read", sync_read)

    def bulk_read(p):
        g = GroupBulkRead(p, ph)
        g.addParam(1, 132, 4)
        g.addParam(2, 126, 2)
        return g.txPacket()

    run("bulk_read", bulk_read)

    def bulk_write(p):
        g = GroupBulkWrite(p, ph)
        g.addParam(1, 116, 4, [0x00, 0x08, 0x00, 0x00])
        g.addParam(2, 64, 1, [0x01])
        return g.txPacket()

    run("bulk_write", bulk_write)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
