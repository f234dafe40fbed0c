"""The flight folder a run writes, and the bus recorder that fills its log.

    FOLDER/scenario.toml        the scenario the run flew (a copy of its file)
    FOLDER/bus.jsonl            every bus message and estimate, in arrival order (below)
    FOLDER/truth.jsonl          ground truth when emulated, or of `swarm camera` on SITL
    FOLDER/tlogs/vehicle-I.tlog each vehicle's MAVLink traffic (pymavlink / MAVProxy tlog)
    FOLDER/logs/NAME.log        each process's output (`swarm up`)
    FOLDER/sitl/vehicle-I/      each SITL instance's working folder (`swarm up` on SITL)
    FOLDER/metrics.json, trajectories.npz, figure.png   the run's results

bus.jsonl starts with a header {"log": "bus", "schema": 1, "mission": NAME}; then one line
per sample on swarm/<mission>/**, with rx = the ground station's bus clock on arrival (s):

    {"rx": s, "key": KEY, "type": TYPE, "msg": {fields}}   a valid message (bus schema)
    {"rx": s, "key": KEY, "dropped": REASON}               a payload that failed validation
    {"rx": s, "key": KEY, "presence": true|false}          a liveliness token appeared/left

TYPE is the bus schema's message type ("state", "observation", "status", "formation-command",
"target-estimate", "action"); fields are exactly the record's fields.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    SCHEMA_VERSION,
    BusDecodeError,
    bus_clock,
    decode_any,
)
from vehicle_link.bus.zenoh_io import Bus
from vehicle_link.errors import FileError
from vehicle_link.flight_log import JsonlWriter
from vehicle_link.mission.loader import scenario_source

BUS_LOG = "bus.jsonl"
TRUTH_LOG = "truth.jsonl"
SCENARIO_FILE = "scenario.toml"
TLOG_DIR = "tlogs"
PROCESS_LOG_DIR = "logs"
SITL_DIR = "sitl"


def start_flight_folder(folder: Path, scenario: str | Path) -> None:
    """Create the folder and put the scenario file in it (kept if already there)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        target = folder / SCENARIO_FILE
        if not target.exists():
            target.write_text(scenario_source(scenario)[0], encoding="utf-8")
    except OSError as exc:
        raise FileError(f"{folder}: cannot write the flight folder: {exc.strerror}") from None


class BusRecorder:
    """Writes every sample of one mission's bus to FOLDER/bus.jsonl, as it arrives."""

    def __init__(self, folder: Path, mission: str) -> None:
        self.mission = keys.check_mission(mission)
        self.writer = JsonlWriter(folder / BUS_LOG)
        self.writer.write({"log": "bus", "schema": SCHEMA_VERSION, "mission": mission})
        self.drops: Counter[str] = Counter()

    def attach(self, bus: Bus) -> None:
        root = f"{keys.ROOT}/{self.mission}"
        bus.subscribe_raw(f"{root}/**", self.on_payload)
        bus.watch_presence(f"{root}/presence/**", self.on_presence)

    def on_payload(self, key: str, payload: bytes) -> None:
        line: dict[str, Any] = {"rx": bus_clock(), "key": key}
        try:
            message = decode_any(payload)
        except BusDecodeError as exc:
            self.drops[str(exc)] += 1
            line["dropped"] = str(exc)
        else:
            line["type"] = message.TYPE
            line["msg"] = vars(message)  # its fields: numbers, strings and tuples of them
        self.writer.write(line)

    def on_presence(self, key: str, alive: bool) -> None:
        self.writer.write({"rx": bus_clock(), "key": key, "presence": alive})

    def close(self) -> None:
        self.writer.close()
