"""Bus payload encoding: msgpack (the wire format) against JSON, for a vehicle state.

Run: `.venv/bin/python bench/bus_encoding.py`. Prints the machine and µs per encode/decode
and the payload size; the ratio is JSON over msgpack in the same run.
"""

from __future__ import annotations

import json
import platform
import timeit
from dataclasses import asdict

import msgpack

from vehicle_link.bus.schema import VehicleState, decode, encode

STATE = VehicleState(
    id=3,
    t=1765650000.123456,
    seq=123456,
    p=(12.345678, -3.21, 10.05),
    v=(1.2, -0.3, 0.01),
    autopilot="ardupilot",
    mode="GUIDED",
    armed=True,
    status="flying",
    battery=0.87,
)


def per_call_us(fn: object, number: int = 20000) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6  # type: ignore[arg-type]


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    plain = {"_schema": 1, "_type": "state", **asdict(STATE)}
    as_json = json.dumps(plain).encode()
    packed = encode(STATE)
    rows = {
        "msgpack": (
            per_call_us(lambda: encode(STATE)),
            per_call_us(lambda: decode(packed, VehicleState)),
            len(packed),
        ),
        "msgpack raw": (
            per_call_us(lambda: msgpack.packb(plain)),
            per_call_us(lambda: msgpack.unpackb(packed)),
            len(packed),
        ),
        "json raw": (
            per_call_us(lambda: json.dumps(plain).encode()),
            per_call_us(lambda: json.loads(as_json)),
            len(as_json),
        ),
    }
    print(f"{'format':>12} {'encode us':>10} {'decode us':>10} {'bytes':>6}")
    for name, (enc, dec, size) in rows.items():
        print(f"{name:>12} {enc:10.2f} {dec:10.2f} {size:6d}")
    (me, md, _), (je, jd, _) = rows["msgpack raw"], rows["json raw"]
    print(f"json/msgpack: encode x{je / me:.1f}, decode x{jd / md:.1f}")
    print("'msgpack' is the bus codec: encode() and decode() with its schema validation;")
    print("'raw' rows are the bare codecs on a prepared dict")


if __name__ == "__main__":
    main()
