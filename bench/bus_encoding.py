"""Bus payload encoding: the bus codec (`encode`, and `decode` with its schema validation)
against the bare msgpack codec, its baseline measured in the same run, and JSON.

Run: `.venv/bin/python bench/bus_encoding.py`. Prints the machine, then for a vehicle state
(the most frequent message) and a formation command µs per encode and decode, the payload
sizes, and each row's ratio to the bare msgpack baseline. Each figure is the best of many
short runs, which keeps out most of the noise of a shared machine.
"""

from __future__ import annotations

import json
import os
import platform
import timeit
from collections.abc import Callable
from typing import Any

import msgpack

from vehicle_link.bus.schema import FormationCommand, M, VehicleState, decode, encode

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
COMMAND = FormationCommand(
    t=1765650000.25,
    seq=4567,
    centre=(10.0, -4.5, 12.0),
    v_c=(1.5, 0.25, 0.0),
    a_c=(0.0, 0.1, 0.0),
    members=tuple(range(1, 11)),
    r_a=6.0,
    k_s=5.0,
    k_r=5.0,
    saturation=3.0,
    obstacles=((20.0, 6.0, 10.0, 3.0, 2.0, 10.0),),
    r_cut=12.0,
)


def per_call_us(fn: Callable[[], object], number: int = 500, repeat: int = 200) -> float:
    """µs per call of fn, the best of `repeat` runs of `number` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def rows(message: M) -> dict[str, tuple[float, float, int]]:
    """(encode µs, decode µs, bytes) of each codec for message."""
    kind = type(message)
    plain: dict[str, Any] = {"_schema": 1, "_type": message.TYPE, **vars(message)}
    packed = encode(message)
    as_json = json.dumps(plain).encode()
    return {
        "msgpack (baseline)": (
            per_call_us(lambda: msgpack.packb(plain)),
            per_call_us(lambda: msgpack.unpackb(packed, raw=False, strict_map_key=True)),
            len(packed),
        ),
        "bus codec": (
            per_call_us(lambda: encode(message)),
            per_call_us(lambda: decode(packed, kind)),
            len(packed),
        ),
        "json": (
            per_call_us(lambda: json.dumps(plain).encode()),
            per_call_us(lambda: json.loads(as_json)),
            len(as_json),
        ),
    }


def main() -> None:
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    )
    for title, table in (("vehicle state", rows(STATE)), ("formation command", rows(COMMAND))):
        base_enc, base_dec, _ = table["msgpack (baseline)"]
        print(f"\n{title}:")
        print(f"{'codec':>20} {'encode us':>10} {'decode us':>10} {'bytes':>6}   ratio to baseline")
        for name, (enc, dec, size) in table.items():
            ratios = f"encode x{enc / base_enc:.2f}, decode x{dec / base_dec:.2f}"
            print(f"{name:>20} {enc:10.2f} {dec:10.2f} {size:6d}   {ratios}")
    print(
        "\n'bus codec' is encode() and decode() with the schema validation; the baseline and"
        "\n'json' are the bare codecs on a prepared map (msgpack decoding as decode() does)"
    )


if __name__ == "__main__":
    main()
