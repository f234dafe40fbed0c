"""`swarm check`: preflight validation of whole missions (vehicle_link.mission.preflight) and
its command line: broken missions are refused with one distinct line naming the key, the
built-in scenarios pass, exit status 0 / 1 / 2 and --json."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from vehicle_link.laws.envelope import Envelope
from vehicle_link.mission.loader import builtin_names, load_scenario, parse_scenario
from vehicle_link.mission.preflight import (
    ERROR,
    WARNING,
    Finding,
    arrangement_fits,
    check,
    fence_room,
    thomson_spacing,
)
from vehicle_link.mission.schema import Scenario


def _text(name: str) -> str:
    return resources.files("vehicle_link.mission").joinpath("scenarios", f"{name}.toml").read_text()


def _edit(text: str, old: str, new: str) -> str:
    """Replace the first line that starts with old (comments are never edited)."""
    pattern = re.compile("^" + re.escape(old), re.MULTILINE)
    assert pattern.search(text), old
    return pattern.sub(new.replace("\\", "\\\\"), text, count=1)


def _mission(base: str, edits: list[tuple[str, str]]) -> str:
    text = _text(base)
    for old, new in edits:
        text = _edit(text, old, new)
    return text


def _scenario(base: str, edits: list[tuple[str, str]]) -> Scenario:
    return parse_scenario(_mission(base, edits), "broken.toml")


def _find(findings: list[Finding], key: str, fragment: str) -> Finding:
    hits = [f for f in findings if f.key == key and fragment in f.message]
    assert hits, f"no finding {key}: …{fragment}… in:\n" + "\n".join(f.line() for f in findings)
    return hits[0]


OBSTACLE = "[[obstacles]]\ncentre = [{}, {}, {}]\nhalf_extents = [{}, {}, {}]\n\n[metrics]"
SEARCH = '\n[formation.on_target_lost]\nbehaviour = "search"\ngrowth = {}\nmax_radius = 30.0\n'

# (id, base scenario, line edits, key, message fragment): each must be an error.
BROKEN = [
    (
        "start-outside-fence",
        "paper-1",
        [("position = [2.0, 2.0, 10.3]", "position = [400.0, 2.0, 10.3]")],
        "vehicles[0].position",
        "starts 100 m outside the geofence (envelope.fence_radius 300 m",
    ),
    (
        "target-outside-fence",
        "paper-1",
        [("position = [5.0, 5.0]", "position = [350.0, 0.0]")],
        "targets[0].position",
        "the target starts 50 m outside the geofence",
    ),
    (
        "orbit-leaves-fence",
        "paper-1",
        [("position = [5.0, 5.0]", "position = [298.0, 0.0]")],
        "targets[0].position",
        "the orbit around the target's start leaves the geofence: it needs r_d + r_a = 3.5 m "
        "inside, the target is 2 m inside",
    ),
    (
        "orbit-leaves-polygon-fence",
        "paper-1",
        [
            (
                "fence_radius = 300.0",
                "fence_polygon = [[-10.0, -10.0], [20.0, -10.0], [20.0, 8.0], [-10.0, 8.0]]",
            )
        ],
        "targets[0].position",
        "the target is 3 m inside (envelope.fence_polygon of 4 vertices)",
    ),
    (
        "moving-target-leaves-fence",
        "paper-2",
        [("duration = 60.0", "duration = 200.0")],
        "targets[0].velocity",
        "the orbit around the target leaves the geofence from t = 105 s at (215, -205)",
    ),
    (
        "waypoint-path-leaves-fence",
        "paper-1",
        [("velocity = [0.0, 0.0]", "waypoints = [[100.0, 0.0], [400.0, 0.0]]\nspeed = 2.0")],
        "targets[0].waypoints",
        "the target itself leaves it at t = 147.8 s, up to 100 m outside",
    ),
    (
        "sphere-above-ceiling",
        "paper-1",
        [("altitude_ceiling = 60.0", "altitude_ceiling = 10.5")],
        "envelope.altitude_ceiling",
        "guidance.altitude + r_a = 10 + 2 = 12 m, is 1.5 m above the ceiling 10.5 m, and no "
        "orientation of the 4 drones' arrangement fits the band [2, 10.5] m",
    ),
    (
        "sphere-below-floor",
        "paper-1",
        [("altitude_floor = 2.0", "altitude_floor = 9.6")],
        "envelope.altitude_floor",
        "guidance.altitude - r_a = 10 - 2 = 8 m, is 1.6 m below the floor 9.6 m, and no",
    ),
    (
        "altitude-outside-band",
        "paper-1",
        [("altitude = 10.0", "altitude = 70.0")],
        "guidance.altitude",
        "the formation altitude 70 m is outside the altitude band [2, 60] m",
    ),
    (
        "start-below-floor",
        "paper-1",
        [("position = [2.0, 2.0, 10.3]", "position = [2.0, 2.0, 1.0]")],
        "vehicles[0].position",
        "starts at z = 1 m, below the floor 2 m",
    ),
    (
        "obstacle-swallows-target",
        "paper-1",
        [("[metrics]", OBSTACLE.format(5.0, 5.0, 10.0, 1.0, 1.0, 5.0))],
        "obstacles[0]",
        "swallows targets[0]'s start (5, 5)",
    ),
    (
        "obstacle-crosses-orbit",
        "paper-1",
        [("[metrics]", OBSTACLE.format(7.0, 5.0, 10.0, 0.5, 0.5, 5.0))],
        "obstacles[0]",
        "crosses the orbit r_d = 1.5 m around targets[0]'s start",
    ),
    (
        "start-inside-obstacle",
        "paper-1",
        [("[metrics]", OBSTACLE.format(2.0, 2.0, 10.0, 0.5, 0.5, 1.0))],
        "vehicles[0].position",
        "starts inside obstacles[0] (0.5 m from its nearest face)",
    ),
    (
        "starts-too-close",
        "paper-1",
        [("position = [2.0, 1.0, 9.7]", "position = [2.0, 2.0, 10.0]")],
        "vehicles[1].position",
        "starts 0.3 m from vehicles[0], closer than envelope.min_separation 0.5 m",
    ),
    (
        "target-faster-than-centre",
        "paper-2",
        [
            ("velocity = [2.0, -2.0]", "velocity = [8.0, 0.0]"),
            ("duration = 60.0", "duration = 30.0"),
        ],
        "guidance.max_speed",
        "targets[0] moves at up to 8 m/s, not below guidance.max_speed 8 m/s",
    ),
    (
        "target-faster-than-drones",
        "paper-2",
        [
            ("velocity = [2.0, -2.0]", "velocity = [5.0, 0.0]"),
            ("max_speed_h = 10.0", "max_speed_h = 4.5"),
            ("duration = 60.0", "duration = 30.0"),
        ],
        "envelope.max_speed_h",
        "targets[0] moves at up to 5 m/s, not below envelope.max_speed_h 4.5 m/s: the drones "
        "cannot follow it",
    ),
    (
        "law-rate-too-low",
        "paper-1",
        [("setpoint_rate = 50.0", "setpoint_rate = 20.0")],
        "formation.setpoint_rate",
        "K·T = 2·k_s·r_a² / setpoint_rate = 40 1/s · 0.05 s = 2 > 1.6",
    ),
    (
        "sphere-too-small-for-separation",
        "paper-1",
        [("r_a = 2.0", "r_a = 0.3")],
        "laws.r_a",
        "4 drones on the sphere r_a = 0.3 m settle 0.4899 m apart (Thomson spacing 1.633·r_a)",
    ),
    (
        "leader-too-close-to-members",
        "paper-3",
        [("min_separation = 0.5", "min_separation = 2.5")],
        "laws.r_a",
        "the leader at the centre is r_a = 2 m from every member",
    ),
    (
        "orbit-too-tight",
        "paper-1",
        [("k_a = 1.0", "k_a = 2.0"), ("v0 = 1.5", "v0 = 3.0")],
        "guidance.r_d",
        "(k_a·v0)²/r_d = 6²/1.5 = 24 m/s² exceeds vehicle.max_accel_h 5 m/s²",
    ),
    (
        "search-faster-than-field",
        "paper-1",
        [("setpoint_rate = 50.0", "setpoint_rate = 50.0" + SEARCH.format(2.0))],
        "formation.on_target_lost.growth",
        "the search circle grows at 2 m/s, not below the field speed k_a·v0 = 1.5 m/s",
    ),
]


@pytest.mark.parametrize(
    ("base", "edits", "key", "fragment"), [b[1:] for b in BROKEN], ids=[b[0] for b in BROKEN]
)
def test_broken_mission_is_refused_naming_the_key(
    base: str, edits: list[tuple[str, str]], key: str, fragment: str
) -> None:
    findings = check(_scenario(base, edits))
    finding = _find(findings, key, fragment)
    assert finding.level == ERROR
    assert finding.line().startswith(f"ERROR {key}: ")
    assert "\n" not in finding.line()


def test_every_broken_mission_has_its_own_message() -> None:
    lines = []
    for _id, base, edits, key, fragment in BROKEN:
        lines.append(_find(check(_scenario(base, edits)), key, fragment).line())
    assert len(set(lines)) == len(BROKEN) >= 10


# (id, base, edits, key, fragment): true warnings, and no error.
WARNED = [
    (
        "envelope-slower-than-centre",
        "paper-2",
        [("max_speed_h = 10.0", "max_speed_h = 4.0")],
        "envelope.max_speed_h",
        "the centre flies at up to 4.328 m/s (k_a·v0 + target speed, within guidance.max_speed), "
        "not below envelope.max_speed_h 4 m/s: the drones lag it where it flies fastest",
    ),
    (
        "ceiling-cuts-the-sphere-top",
        "paper-1",
        [("altitude_ceiling = 60.0", "altitude_ceiling = 11.0")],
        "envelope.altitude_ceiling",
        "is 1 m above the ceiling 11 m: the 4 drones fit only in some orientations",
    ),
    (
        "saturation-above-envelope",
        "paper-2",
        [("max_speed_h = 10.0", "max_speed_h = 6.0")],
        "laws.saturation",
        "4.328 m/s plus laws.saturation 3 m/s = 7.328 m/s exceeds envelope.max_speed_h 6 m/s",
    ),
    (
        "field-plus-target-saturates",
        "paper-2",
        [("max_speed = 8.0", "max_speed = 4.0")],
        "guidance.max_speed",
        "k_a·v0 = 1.5 m/s plus the target's 2.828 m/s = 4.328 m/s exceeds guidance.max_speed 4",
    ),
    (
        "law-rate-marginal",
        "paper-1",
        [("setpoint_rate = 50.0", "setpoint_rate = 30.0")],
        "formation.setpoint_rate",
        "K·T = 2·k_s·r_a² / setpoint_rate = 40 1/s · 0.03333 s = 1.333 > 1.25",
    ),
    (
        "floor-close-to-sphere",
        "paper-1",
        [("altitude_floor = 2.0", "altitude_floor = 7.5")],
        "envelope.altitude_floor",
        "is only 0.5 m from the floor 7.5 m (margin 1 m)",
    ),
    (
        "target-beyond-cameras",
        "paper-1",
        [("position = [5.0, 5.0]", "position = [60.0, 5.0]")],
        "tracking.cue",
        "targets[0] is 58.08 m from the nearest vehicle, beyond every camera's footprint",
    ),
    (
        "cue-far-from-target",
        "paper-3",
        [("cue = [40.0, 40.0]", "cue = [0.0, 40.0]")],
        "tracking.cue",
        "the formation orbits the cue without seeing it",
    ),
    (
        "orbit-beyond-cameras",
        "paper-1",
        [("r_d = 1.5", "r_d = 30.0")],
        "guidance.r_d",
        "no camera sees the target: the drones are at least 28 m off it",
    ),
    (
        "obstacle-near-orbit",
        "paper-1",
        [("[metrics]", OBSTACLE.format(8.5, 5.0, 10.0, 0.5, 0.5, 5.0))],
        "obstacles[0]",
        "inside r_d + r_a = 3.5 m: drones on the orbit are pushed around it",
    ),
    (
        "leader-unused",
        "paper-1",
        [('mode = "virtual"', 'mode = "virtual"\nleader = 2')],
        "formation.leader",
        "is unused in virtual mode",
    ),
    (
        "centre-start-unused",
        "paper-3",
        [("centre_start = [1.0, 1.0, 5.5]", "centre_start = [3.0, 1.0, 5.5]")],
        "formation.centre_start",
        "is unused in leader mode: the centre is vehicles[0]",
    ),
    (
        "centre-starts-on-the-ground",
        "paper-1",
        [("centre_start = [0.0, 0.0, 10.0]", "centre_start = [0.0, 0.0, 0.0]")],
        "formation.centre_start",
        "the virtual centre starts at z = 0 m, outside the altitude band [2, 60] m",
    ),
    (
        "no-geofence",
        "paper-1",
        [("fence_radius = 300.0", ""), ("fence_centre = [0.0, 0.0]", "")],
        "envelope.fence_radius",
        "no geofence",
    ),
    (
        "no-separation",
        "paper-1",
        [("min_separation = 0.5", "min_separation = 0.0")],
        "envelope.min_separation",
        "only the repulsion law keeps the drones apart",
    ),
    (
        "search-reaches-fence",
        "paper-1",
        [
            ("setpoint_rate = 50.0", "setpoint_rate = 50.0" + SEARCH.format(0.5)),
            ("fence_radius = 300.0", "fence_radius = 30.0"),
        ],
        "formation.on_target_lost.max_radius",
        "max_radius + r_a = 32 m from it, but the track comes within 22.93 m of the geofence",
    ),
    (
        "manoeuvring-target-may-leave-fence",
        "paper-1",
        [
            ("velocity = [0.0, 0.0]", "manoeuvre = 0.5\nseed = 3"),
            ("fence_radius = 300.0", "fence_radius = 30.0"),
        ],
        "targets[0].manoeuvre",
        "the orbit around the target leaves the geofence",
    ),
    (
        "climb-faster-than-envelope",
        "paper-1",
        [("max_climb = 1.5", "max_climb = 3.5")],
        "guidance.max_climb",
        "the centre climbs at up to 3.5 m/s, not below envelope.max_speed_v 3 m/s",
    ),
]


@pytest.mark.parametrize(
    ("base", "edits", "key", "fragment"), [w[1:] for w in WARNED], ids=[w[0] for w in WARNED]
)
def test_degraded_mission_is_warned_not_refused(
    base: str, edits: list[tuple[str, str]], key: str, fragment: str
) -> None:
    findings = check(_scenario(base, edits))
    assert _find(findings, key, fragment).level == WARNING
    assert [f.line() for f in findings if f.level == ERROR] == []


def test_target_without_cue_beyond_cameras_makes_the_formation_wait() -> None:
    p3 = load_scenario("paper-3")
    findings = check(dataclasses.replace(p3, tracking=dataclasses.replace(p3.tracking, cue=None)))
    finding = _find(findings, "tracking.cue", "the formation waits around vehicles[0].position")
    assert finding.level == WARNING
    assert finding.values["distance"] == pytest.approx(math.hypot(40 - 3.5, 40 - 3.5))


def test_moving_target_reaching_the_cameras_says_when() -> None:
    # starts 20 m east, drives west past the formation: seen from the waiting sphere later
    s = _scenario(
        "paper-1",
        [
            ("position = [5.0, 5.0]", "position = [20.0, 0.0]"),
            ("velocity = [0.0, 0.0]", "velocity = [-1.0, 0.0]"),
        ],
    )
    finding = _find(check(s), "tracking.cue", "until a target comes into view (t = ")
    assert finding.level == WARNING


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenarios_pass(name: str) -> None:
    findings = check(load_scenario(name))
    assert [f.line() for f in findings if f.level == ERROR] == []


def test_findings_come_errors_first_with_numbers() -> None:
    s = _scenario(
        "paper-2",
        [
            ("max_speed_h = 10.0", "max_speed_h = 6.0"),
            ("setpoint_rate = 50.0", "setpoint_rate = 20.0"),
        ],
    )
    findings = check(s)
    assert [f.level for f in findings] == [ERROR, WARNING]
    rate = findings[0]
    assert rate.key == "formation.setpoint_rate" and rate.check == "loop-rate"
    assert rate.values == {"K": 40.0, "T": 0.05, "KT": 2.0, "setpoint_rate": 20.0}
    assert rate.as_dict()["values"] == rate.values


def test_thomson_spacing_matches_the_known_arrangements() -> None:
    known = {2: 2.0, 3: math.sqrt(3), 4: math.sqrt(8 / 3), 5: math.sqrt(2), 6: math.sqrt(2)}
    known[12] = 1.0514622  # icosahedron edge on the unit sphere
    for n, d in known.items():
        assert thomson_spacing(n) == pytest.approx(d, rel=2e-3), n
    assert thomson_spacing(1) == math.inf
    assert 0 < thomson_spacing(500) < thomson_spacing(100) < thomson_spacing(50)


def test_a_pressed_formation_fits_by_turning_if_it_can() -> None:
    # a tetrahedron's lowest orientation has its face at -r_a/3, its flattest ±r_a/√3
    assert arrangement_fits(4, below=25.0, above=0.34)
    assert not arrangement_fits(4, below=25.0, above=0.30)
    assert arrangement_fits(4, below=0.6, above=0.6)
    assert not arrangement_fits(4, below=0.5, above=0.5)
    assert arrangement_fits(2, below=25.0, above=0.0)  # a horizontal pair
    assert not arrangement_fits(12, below=25.0, above=0.5)


def test_fence_room_is_signed_distance() -> None:
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    env = Envelope(
        max_speed_h=5, max_speed_v=2, altitude_floor=1, altitude_ceiling=50, fence_polygon=square
    )
    room = fence_room(env, np.array([[5.0, 5.0], [1.0, 5.0], [13.0, 14.0], [-2.0, 5.0]]))
    assert room == pytest.approx([5.0, 1.0, -5.0, -2.0])
    disc = Envelope(
        max_speed_h=5,
        max_speed_v=2,
        altitude_floor=1,
        altitude_ceiling=50,
        fence_radius=10.0,
        fence_centre=(1.0, 0.0),
    )
    assert fence_room(disc, np.array([[1.0, 0.0], [1.0, 13.0]])) == pytest.approx([10.0, -3.0])


# --- the command line ------------------------------------------------------------------------


def _write(tmp_path: Path, base: str, edits: list[tuple[str, str]]) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(_mission(base, edits), encoding="utf-8")
    return path


def test_cli_builtin_passes_with_exit_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "paper-1"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1] == "paper-1.toml: 0 errors, 0 warnings: ok to fly"


def test_cli_errors_exit_1_one_line_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(
        tmp_path,
        "paper-1",
        [
            ("setpoint_rate = 50.0", "setpoint_rate = 20.0"),
            ("altitude_floor = 2.0", "altitude_floor = 7.5"),
        ],
    )
    assert main(["check", str(path)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("ERROR formation.setpoint_rate: the sphere loop's K·T = ")
    assert lines[1].startswith("WARNING envelope.altitude_floor: ")
    assert lines[-1] == f"{path}: 1 error, 1 warning: must not fly"
    assert len(lines) == 3


def test_cli_warnings_only_exit_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "paper-1", [("setpoint_rate = 50.0", "setpoint_rate = 30.0")])
    assert main(["check", str(path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("WARNING formation.setpoint_rate: ")
    assert lines[-1].endswith("0 errors, 1 warning: ok to fly")


def test_cli_schema_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "paper-1", [("r_a = 2.0", "r_a = -1.0")])
    assert main(["check", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.strip() == (
        f"swarm: error: {path}: laws.r_a: must be a finite number > 0, got -1.0"
    )


def test_cli_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "paper-1", [("r_a = 2.0", "r_a = 0.3")])
    assert main(["check", str(path), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["source"] == str(path) and report["scenario"] == "paper-1"
    assert (report["ok"], report["errors"], report["warnings"]) == (False, 1, 0)
    (finding,) = report["findings"]
    assert finding["level"] == "error" and finding["key"] == "laws.r_a"
    assert finding["check"] == "spacing"
    assert finding["values"]["spacing"] == pytest.approx(0.3 * thomson_spacing(4))

    assert main(["check", "paper-4", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is True and report["errors"] == 0


def test_cli_json_schema_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, "paper-1", [("r_a = 2.0", "r_a = -1.0")])
    assert main(["check", "--json", str(path)]) == 2
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["ok"] is False and report["scenario"] is None
    (finding,) = report["findings"]
    assert (finding["key"], finding["check"]) == ("laws.r_a", "schema")
    assert finding["message"] == "must be a finite number > 0, got -1.0"
    assert "laws.r_a" in captured.err

    assert main(["check", "--json", str(tmp_path / "missing.toml")]) == 2
    report = json.loads(capsys.readouterr().out)
    assert report["findings"][0]["key"] == "" and "cannot read" in report["findings"][0]["message"]


def test_cli_in_a_child_process(tmp_path: Path) -> None:
    path = _write(tmp_path, "paper-1", [("r_a = 2.0", "r_a = 0.3")])
    result = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "check", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 1, result.stderr
    assert "ERROR laws.r_a: 4 drones on the sphere r_a = 0.3 m" in result.stdout
