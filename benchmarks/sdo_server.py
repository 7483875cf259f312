"""CPU per SDO request of toecan's SDO server (``toecan.sdoserver``) beside canopen 2.4.1's own server.

Feeds the same requests (expedited upload and download of 0x1017, a
segmented upload of 0x1008) straight into ``on_request`` of a wheel sensor
node's server, with a network that drops the answers: the server's own cost,
without the bus. Figures, not a test.

    .venv/bin/python benchmarks/sdo_server.py [--rounds 3000]
"""

from __future__ import annotations

import argparse
import struct
import time

from canopen.sdo import SdoServer as CanopenSdoServer

from toecan.node import WheelSensorNode


class _Source:
    rate_hz = 100.0

    def read_until(self, t_s: float) -> object:
        raise RuntimeError("not sampled in this benchmark")

    def close(self) -> None:
        pass


class _Network:
    def send_message(self, can_id: int, data: bytes) -> None:
        pass


REQUESTS = (
    struct.pack("<BHB4x", 0x40, 0x1017, 0),
    struct.pack("<BHBH2x", 0x2B, 0x1017, 0, 100),
    struct.pack("<BHB4x", 0x40, 0x1008, 0),
    bytes([0x60]) + bytes(7),
    bytes([0x70]) + bytes(7),
    bytes([0x60]) + bytes(7),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3000)
    args = parser.parse_args()
    node = WheelSensorNode(1, _Source(), sample_thread=False)
    for name, server in (("toecan.sdoserver", node.sdo), ("canopen 2.4.1", CanopenSdoServer(0x601, 0x581, node))):
        server.network = _Network()
        t0 = time.process_time()
        for _ in range(args.rounds):
            for request in REQUESTS:
                server.on_request(0x601, bytearray(request), 0.0)
        per_request = (time.process_time() - t0) / (args.rounds * len(REQUESTS))
        print(f"{name:18} {per_request * 1e6:6.1f} µs CPU per request")


if __name__ == "__main__":
    main()
