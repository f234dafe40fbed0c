"""The SITL plan (sim_vehicle/sitl.py) without running anything: homes per vehicle, ports
equal to the agents' layouts, argv / environment / parameter files, the builds found from the
environment, and errors that name the option or variable."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.up import UpOptions, child_commands
from sim_vehicle.sitl import (
    SitlBinaries,
    SitlInstance,
    SitlOptions,
    find_binaries,
    plan,
    prepare,
)
from vehicle_link.clock import Clock, use_clock
from vehicle_link.frames import enu_to_geodetic
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import load_scenario

SCENARIO = load_scenario("paper-1")
ENV = {"PATH": "/usr/bin:/bin"}
ARDUPILOT = SitlBinaries("ardupilot", Path("/opt/ap/arducopter"), defaults=Path("/opt/ap/c.parm"))
PX4 = SitlBinaries(
    "px4",
    Path("/opt/px4/bin/px4"),
    rootfs=Path("/opt/px4/etc"),
    commands=("px4-alias.sh", "px4-commander", "px4-param"),
)
BUILDS = {"ardupilot": ARDUPILOT, "px4": PX4}


def _plan(autopilot: str, workdir: Path, **options: object) -> list[SitlInstance]:
    opts = SitlOptions(autopilot, workdir=workdir, **options)  # type: ignore[arg-type]
    return plan(SCENARIO, opts, BUILDS[autopilot], ENV)


def _ground(index: int) -> tuple[float, float, float]:
    """Vehicle `index`'s start (x, y) on the terrain, geodetic."""
    v = SCENARIO.vehicles[index].position
    enu = np.array([[v[0], v[1], SCENARIO.terrain_height]])
    lat, lon, alt = enu_to_geodetic(enu, SCENARIO.origin)
    return float(lat[0]), float(lon[0]), float(alt[0])


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_each_vehicle_has_its_own_home_its_id_and_the_agents_port(
    autopilot: str, tmp_path: Path
) -> None:
    instances = _plan(autopilot, tmp_path, first=1, count=2, offset=3)
    template, base, stride = LAYOUTS[autopilot]
    assert [i.vehicle_id for i in instances] == [2, 3]
    assert [i.sysid for i in instances] == [2, 3]
    assert [i.instance for i in instances] == [3, 4]
    assert [i.agent_url for i in instances] == [
        template.format(port=base + stride * n) for n in (3, 4)
    ]
    assert [i.cwd for i in instances] == [tmp_path / "vehicle-2", tmp_path / "vehicle-3"]
    assert all(i.log.parent == i.cwd for i in instances)
    for instance, index in zip(instances, (1, 2), strict=True):
        assert instance.home == pytest.approx(_ground(index), abs=1e-9)
    assert instances[0].home[:2] != instances[1].home[:2]


def test_the_whole_mission_by_default(tmp_path: Path) -> None:
    instances = _plan("ardupilot", tmp_path)
    assert [i.vehicle_id for i in instances] == list(range(1, SCENARIO.n_vehicles + 1))
    assert [i.agent_url for i in instances][:2] == ["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770"]


def test_ardupilot_argv_and_parameter_file(tmp_path: Path) -> None:
    a, b = _plan("ardupilot", tmp_path, count=2, speedup=2.0)
    lat, lon, alt = a.home
    assert a.argv[0] == "/opt/ap/arducopter"
    argv = " ".join(b.argv)
    for part in ("-w", "-I 1", "--model +", "--speedup 2", "--sysid 2"):
        assert f" {part} " in argv
    assert f"--home {lat:.9f},{lon:.9f},{alt:.3f},0" in " ".join(a.argv)
    assert a.argv[a.argv.index("--defaults") + 1] == f"/opt/ap/c.parm,{a.cwd / 'extra.parm'}"
    assert a.camera_url == "tcp:127.0.0.1:5762"
    assert b.camera_url == "tcp:127.0.0.1:5772"
    assert a.env == ENV
    ((name, text),) = a.files
    assert name == "extra.parm"
    assert dict(line.split() for line in text.splitlines()) == {
        "GUID_TIMEOUT": "2",  # 1 s x speedup
        "FS_GCS_ENABLE": "5",
        "FS_GCS_TIMEOUT": "10",
        "MAV_GCS_SYSID": "250",
        "SYSID_MYGCS": "250",
    }


def test_on_the_agents_sped_up_clock_the_timeouts_stay_unscaled(tmp_path: Path) -> None:
    """`swarm up --speedup 2` puts the agents on the same clock as ArduPilot SITL's: their
    setpoint and heartbeat gaps are simulated seconds already, so the failsafe timeouts are
    the wall-clock run's (GUID_TIMEOUT 1, FS_GCS_TIMEOUT 5), while the SITL runs at x2."""
    (a,) = _plan("ardupilot", tmp_path, count=1, speedup=2.0, shared_clock=True)
    assert " --speedup 2 " in " ".join(a.argv)
    params = dict(line.split() for line in a.files[0][1].splitlines())
    assert (params["GUID_TIMEOUT"], params["FS_GCS_TIMEOUT"]) == ("1", "5")


def test_swarm_up_puts_sitl_and_cameras_on_the_runs_clock(tmp_path: Path) -> None:
    """Every child of a sped-up `swarm up` on ArduPilot SITL gets the one clock (--speedup and
    --clock-epoch): the station, the agents, the SITL instances and their cameras; PX4 SIH is
    refused."""
    options = UpOptions("paper-1", vehicles="ardupilot-sitl", speedup=2.0)
    use_clock(Clock(2.0, 1_800_000_000.0))
    try:
        commands = child_commands(SCENARIO, tmp_path, options, 5760, "tcp/127.0.0.1:7447")
    finally:
        use_clock(Clock())
    assert set(commands) == {"gcs", "sitl", "camera", *(f"agents-{k}" for k in range(1, 5))}
    for name, argv in commands.items():
        k = argv.index("--speedup")
        assert argv[k + 1] == "2.0", name
        assert argv[argv.index("--clock-epoch") + 1] == "1800000000.0", name
    with pytest.raises(ValueError, match="speedup: flies emulator or ardupilot-sitl only"):
        UpOptions("paper-1", vehicles="px4-sitl", speedup=2.0)


def test_px4_argv_environment_and_command_links(tmp_path: Path) -> None:
    a, b = _plan("px4", tmp_path, count=2, offset=2)
    assert b.argv == (str(b.cwd / "bin" / "px4"), "-i", "3", "-d", "/opt/px4/etc")
    assert (a.camera_url, b.camera_url) == ("udpout:127.0.0.1:14282", "udpout:127.0.0.1:14283")
    assert a.env["PX4_PARAM_MAV_SYS_ID"] == "1"
    assert b.env["PATH"] == f"{b.cwd / 'bin'}:/usr/bin:/bin"
    lat, lon, alt = b.home
    expected = {
        "PX4_SYS_AUTOSTART": "10040",
        "PX4_SIMULATOR": "sihsim",
        "PX4_SIM_MODEL": "sihsim_quadx",
        "PX4_SIM_SPEED_FACTOR": "1",
        "PX4_HOME_LAT": f"{lat:.9f}",
        "PX4_HOME_LON": f"{lon:.9f}",
        "PX4_HOME_ALT": f"{alt:.3f}",
        "PX4_PARAM_MAV_SYS_ID": "2",
        "PX4_PARAM_COM_OF_LOSS_T": "1",
        "PX4_PARAM_COM_OBL_RC_ACT": "5",
        "PX4_PARAM_COM_RC_IN_MODE": "4",
        "PX4_PARAM_NAV_DLL_ACT": "3",
        "PX4_PARAM_MPC_XY_VEL_P_ACC": "3",
        "PX4_PARAM_MPC_XY_VEL_I_ACC": "2",
    }
    assert {k: b.env[k] for k in expected} == expected
    assert dict(b.links) == {
        "bin/px4": "/opt/px4/bin/px4",
        "bin/px4-alias.sh": "/opt/px4/bin/px4-alias.sh",
        "bin/px4-commander": "px4",
        "bin/px4-param": "px4",
    }
    assert "parameters.bson" in b.stale
    assert _plan("px4", tmp_path, speedup=2.5)[0].env["PX4_PARAM_COM_OF_LOSS_T"] == "2.5"


def test_prepare_writes_files_and_links_and_clears_stale_state(tmp_path: Path) -> None:
    (a,) = _plan("px4", tmp_path, count=1)
    a.cwd.mkdir(parents=True)
    (a.cwd / "parameters.bson").write_bytes(b"old")
    prepare(a)
    prepare(a)  # again: links replaced
    assert not (a.cwd / "parameters.bson").exists()
    assert (a.cwd / "bin" / "px4-param").readlink() == Path("px4")
    (b,) = _plan("ardupilot", tmp_path / "ap", count=1)
    prepare(b)
    assert (b.cwd / "extra.parm").read_text().startswith("GUID_TIMEOUT 1\n")


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"autopilot": "inav"}, "autopilot: one of ardupilot, px4"),
        ({"count": 0}, "count: must be >= 1"),
        ({"first": -1}, "first: must be >= 0"),
        ({"speedup": 0.0}, "speedup: must be > 0"),
        ({"speedup": math.inf}, "speedup: must be > 0"),
        ({"offset": -1}, "instance-offset: must be >= 0"),
    ],
)
def test_bad_options_name_the_option(options: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=f"^{message}"):
        SitlOptions(**{"autopilot": "px4", **options})  # type: ignore[arg-type]


def test_a_plan_that_does_not_fit_names_the_options(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^first/count: vehicles 3\.\.4 are not within"):
        _plan("ardupilot", tmp_path, first=3, count=2)
    with pytest.raises(ValueError, match=r"^instance-offset/count: PX4 runs instances 0\.\.9"):
        _plan("px4", tmp_path, count=2, offset=9)
    with pytest.raises(ValueError, match=r"^autopilot: px4 options with ardupilot builds"):
        plan(SCENARIO, SitlOptions("px4"), ARDUPILOT, ENV)


def test_builds_from_the_environment(tmp_path: Path) -> None:
    binary = tmp_path / "ap" / "arducopter"
    binary.parent.mkdir()
    binary.touch()
    with pytest.raises(ValueError, match=r"^ARDUPILOT_SITL: not set; set it to the path of"):
        find_binaries("ardupilot", {})
    with pytest.raises(ValueError, match=r"^ARDUPILOT_SITL: .*/nothing does not exist"):
        find_binaries("ardupilot", {"ARDUPILOT_SITL": str(tmp_path / "nothing")})
    with pytest.raises(ValueError, match=r"^ARDUPILOT_SITL: no copter\.parm next to"):
        find_binaries("ardupilot", {"ARDUPILOT_SITL": str(binary)})
    (binary.parent / "copter.parm").touch()
    assert find_binaries("ardupilot", {"ARDUPILOT_SITL": str(binary)}).defaults == (
        binary.parent / "copter.parm"
    )
    other = tmp_path / "other.parm"
    with pytest.raises(ValueError, match=r"^ARDUPILOT_SITL_DEFAULTS: .* does not exist"):
        find_binaries(
            "ardupilot", {"ARDUPILOT_SITL": str(binary), "ARDUPILOT_SITL_DEFAULTS": str(other)}
        )
    other.touch()
    env = {"ARDUPILOT_SITL": str(binary), "ARDUPILOT_SITL_DEFAULTS": str(other)}
    assert find_binaries("ardupilot", env).defaults == other

    px4 = tmp_path / "px4"
    with pytest.raises(ValueError, match=r"^PX4_SITL_DIR: not set"):
        find_binaries("px4", {})
    (px4 / "bin").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"^PX4_SITL_DIR: .* has no bin/px4$"):
        find_binaries("px4", {"PX4_SITL_DIR": str(px4)})
    for name in ("px4", "px4-alias.sh", "px4-ekf2"):
        (px4 / "bin" / name).touch()
    with pytest.raises(ValueError, match=r"^PX4_SITL_DIR: .* has no etc/init.d-posix/rcS$"):
        find_binaries("px4", {"PX4_SITL_DIR": str(px4)})
    (px4 / "etc" / "init.d-posix").mkdir(parents=True)
    (px4 / "etc" / "init.d-posix" / "rcS").touch()
    found = find_binaries("px4", {"PX4_SITL_DIR": str(px4)})
    assert found == SitlBinaries(
        "px4", px4 / "bin" / "px4", rootfs=px4 / "etc", commands=("px4-alias.sh", "px4-ekf2")
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--count", "0"], "swarm: error: --count: must be >= 1, got 0"),
        (["--speedup", "-1"], "swarm: error: --speedup: must be > 0, got -1.0"),
        (["--first", "4"], "swarm: error: --first/count: vehicles 4..3 are not within"),
        (["--instance-offset", "9"], "swarm: error: --instance-offset/count: PX4 runs"),
    ],
)
def test_swarm_sitl_bad_input_is_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    px4 = tmp_path / "px4"
    (px4 / "bin").mkdir(parents=True)
    (px4 / "bin" / "px4").touch()
    (px4 / "etc" / "init.d-posix").mkdir(parents=True)
    (px4 / "etc" / "init.d-posix" / "rcS").touch()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PX4_SITL_DIR", str(px4))
        code = main(["sitl", "--mission", "paper-1", "--autopilot", "px4", *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(message)
    assert err.count("\n") == 1


def test_swarm_sitl_without_the_build_names_the_variable(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("ARDUPILOT_SITL", raising=False)
    assert main(["sitl", "--mission", "paper-1", "--autopilot", "ardupilot"]) == 2
    assert capsys.readouterr().err == (
        "swarm: error: ARDUPILOT_SITL: not set; set it to the path of your arducopter SITL build\n"
    )
