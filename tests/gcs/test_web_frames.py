"""The web console's records: the frame of a station snapshot says what the terminal view
says of the same snapshot; the layout holds the mission's geometry (avoidance ellipses and
bands, fence, altitude band, the cursor's lat/lon plane); the truth log is read as it
grows; `--web [HOST:]PORT` is parsed with one-line errors."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from estimator import Estimate, TrackStatus
from gcs.web.address import parse_web_address
from gcs.web.frames import frame, layout
from gcs.web.truth import TruthTail
from tests.gcs.test_live_view import _snapshot, _state, _text
from vehicle_link.mission.loader import load_scenario

ORIGIN = load_scenario("paper-1").origin


def _frame(**kw: object) -> dict[str, object]:
    record = frame(_snapshot(**kw), ORIGIN)
    json.dumps(record, allow_nan=False)  # what the server sends: strict JSON
    return record


def _vehicles(record: dict[str, object]) -> dict[int, dict[str, object]]:
    vehicles = record["vehicles"]
    assert isinstance(vehicles, list)
    return {v["id"]: v for v in vehicles}


def test_a_frame_says_what_the_terminal_view_says() -> None:
    snap = _snapshot()
    text, record = _text(snap), _frame()
    vehicles = _vehicles(record)
    assert sorted(vehicles) == [1, 2, 3]  # heard of by state or presence, as the view lists
    one = vehicles[1]
    assert (one["role"], one["mode"], one["armed"], one["status"]) == (
        "member", "GUIDED", True, "flying",
    )  # fmt: skip
    assert one["formation_error"] == 0.5 and "0.50 m" in text
    assert one["link_age"] == pytest.approx(0.2) and one["stale"] is False
    assert one["battery"] == 0.8 and one["p"] == [12.5, 0.0, 10.0]
    assert vehicles[2] == {"id": 2, "role": "-"}  # present, no state yet ("no state")
    three = vehicles[3]
    assert three["role"] == "gone" and three["stale"] is True and three["formation_error"] is None
    assert record["orbit_error"] == 1.5 and re.search(r"orbit error +1\.50 m", text)
    assert record["members"] == [1] and "N = 1 (1)" in text
    assert (record["command_rate"], record["commands_sent"], record["behind"]) == (
        10.04,
        1234,
        False,
    )
    assert record["drops_total"] == 3 and record["drops"] == [
        ["swarm/paper-1/vehicle/9/state", "not msgpack", 3]
    ]
    details = [e["detail"] for e in record["events"]]  # type: ignore[attr-defined]
    assert details == [f"event {i}" for i in range(2, 10)]  # the terminal's last 8
    estimate = record["estimate"]
    assert estimate == {
        "status": "confirmed", "usable": True, "p": [10.0, 0.0], "v": [1.0, -1.0],
        "speed": pytest.approx(math.sqrt(2), abs=1e-3), "ellipse": [2.0, 1.0, 0.0],
        "age": pytest.approx(0.3),
    }  # fmt: skip
    assert "2.00 x 1.00 m at 0°" in text


def test_a_frame_says_when_the_station_falls_behind() -> None:
    late = (
        _state(1, (12.5, 0.0, 10.0), 0.2, missed=40),
        _state(2, (0.0, 2.0, 10.0), 0.1, missed=2),
    )
    record = _frame(command_rate=4.4, states=late)
    assert record["behind"] is True and record["late_steps"] == 42
    assert "behind: under 90% of 10 Hz · 42 agent steps" in _text(
        _snapshot(command_rate=4.4, states=late)
    )


def test_a_frame_without_a_track() -> None:
    lost = Estimate(1.8e9, np.full(4, math.nan), np.full((4, 4), math.nan), TrackStatus.NONE)
    record = _frame(estimate=lost, guidance="searching", search_radius=7.25, members=())
    assert record["estimate"] == {"status": "none"} and record["orbit_error"] is None
    assert record["guidance"] == "searching" and record["search_radius"] == 7.25
    assert _frame(estimate=None)["estimate"] is None


def test_vehicles_lat_lon_are_the_wgs84_conversion_of_their_position() -> None:
    one = _vehicles(_frame())[1]
    lat, lon, alt = pymap3d.enu2geodetic(12.5, 0.0, 10.0, ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
    assert one["lat"] == pytest.approx(lat, abs=1e-7)
    assert one["lon"] == pytest.approx(lon, abs=1e-7)
    assert one["alt"] == pytest.approx(alt, abs=0.01)


def test_the_layout_holds_the_mission_geometry() -> None:
    s = load_scenario("paper-4")
    record = layout(s, 20.0)
    json.dumps(record, allow_nan=False)
    (obstacle,) = record["obstacles"]
    assert obstacle["centre"] == [20.0, 6.0, 10.0] and obstacle["half_extents"] == [3.0, 2.0, 10.0]
    margin = s.avoidance.margin
    assert obstacle["ellipse"] == pytest.approx(
        [math.sqrt(2) * 3 + margin, math.sqrt(2) * 2 + margin], abs=1e-3
    )
    assert obstacle["band"] == [-0.5, 20.5]  # z_o ± (l3 + margin)
    assert record["altitude"] == [s.envelope.altitude_floor, s.envelope.altitude_ceiling]
    assert record["fence"] == {"centre": [0.0, 0.0], "radius": s.envelope.fence_radius}
    assert (record["r_d"], record["r_a"], record["view_only"]) == (1.5, 2.0, True)
    assert len(record["starts"]) == s.n_vehicles


def test_the_cursor_plane_is_within_20_cm_of_wgs84_within_a_kilometre() -> None:
    """The page's lat/lon of a point: origin + (y, x) / metres_per_degree."""
    m = layout(load_scenario("paper-1"), 20.0)["metres_per_degree"]
    for x, y in ((1000.0, 0.0), (0.0, -1000.0), (700.0, 700.0), (3.0, 4.0)):
        lat, lon = ORIGIN.lat + y / m["lat"], ORIGIN.lon + x / m["lon"]
        e, n, _ = pymap3d.geodetic2enu(lat, lon, ORIGIN.alt, ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
        assert math.hypot(e - x, n - y) < 0.2, (x, y, e, n)


def test_the_truth_log_is_read_as_it_grows(tmp_path: Path) -> None:
    path = tmp_path / "truth.jsonl"
    tail = TruthTail(path)
    assert tail.latest() is None  # not written yet
    with path.open("w", encoding="utf-8") as log:
        log.write('{"log": "truth", "rate": 10}\n')
        log.write('{"t": 0, "utc": 100.0, "targets": [[1, 2, 0]], "targets_v": [[0, 0, 0]]}\n')
        log.write('{"t": 0.1, "utc": 100.1, "targets": [[1, 2')  # being written
        log.flush()
        first = tail.latest()
        assert first is not None and first.utc == 100.0 and first.targets == ((1.0, 2.0, 0.0),)
        log.write(', 0]], "targets_v": [[0.5, 0, 0]]}\n{"event": "targets-start", "utc": 1}\n')
        log.write('{"utc": 100.2, "targets": [[1, "x", 0]], "targets_v": [[0, 0, 0]]}\n')
        log.write("not json\n")
        log.flush()
        latest = tail.latest()
    assert latest is not None and latest.utc == 100.1 and latest.targets_v == ((0.5, 0.0, 0.0),)
    assert tail.malformed == 2
    assert latest.as_json() == {"utc": 100.1, "targets": [[1.0, 2.0, 0.0]],
                                "targets_v": [[0.5, 0.0, 0.0]]}  # fmt: skip
    tail.close()


@pytest.mark.parametrize(
    ("text", "host", "port"),
    [("8000", "127.0.0.1", 8000), ("0.0.0.0:80", "0.0.0.0", 80), ("[::1]:0", "::1", 0),
     ("localhost:9000", "localhost", 9000)],
)  # fmt: skip
def test_web_addresses(text: str, host: str, port: int) -> None:
    address = parse_web_address(text)
    assert (address.host, address.port) == (host, port)
    assert address.loopback == (host != "0.0.0.0")


@pytest.mark.parametrize(
    ("text", "says"),
    [("http", "the port is not a number"), ("host:", "the port is not a number"),
     (":80", "the host is empty"), ("70000", "a port is 0..65535, got 70000"),
     ("a b:80", "malformed")],
)  # fmt: skip
def test_bad_web_addresses_say_why(text: str, says: str) -> None:
    with pytest.raises(ValueError, match=f"^web: .*{re.escape(says)}"):
        parse_web_address(text)
