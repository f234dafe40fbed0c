"""Every command the user guide (docs/*.md) shows is exercised.

The shell commands of the ```sh blocks are extracted (tests/guide.py) and, after
substituting the guide's placeholders (DEVICE, HOST, FOLDER), each one is checked:

* `swarm ...`: the command line accepts it (`gcs.cli.build_parser().parse_args`) and its
  subcommand's `--help` works; the cheap ones run here (`swarm scenarios`, `swarm check`,
  `swarm keys init`, a `swarm sim` of at most 5 s, `swarm plot` on a `swarm sim` folder);
  every other one must be run end to end by tests/e2e/test_guide.py (`tests.guide.walked`),
  or be listed there as to do (an expected failure here): anything else fails;
* `mavlogdump.py ...`: run on a tlog written here with pymavlink (and by test_guide on a
  flight's own);
* `python -m vehicle_link.mission.reference`: run;
* `make TARGET`: `make demo` runs exactly the quick start's `swarm up` (which test_guide
  runs), `make test` runs pytest;
* `pip install .`: tests/test_packaging.py runs it in a checkout (`SOURCE_INSTALL`).

The ```python blocks run against a flight folder whose bus.jsonl is written by the ground
station's own recorder; the ```toml blocks must use only keys of the mission schema.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
import shlex
import struct
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs import cli
from gcs.recording import BusRecorder
from tests import guide, test_packaging
from tests.guide import COMMANDS, DOCS, PAGES, ROOT, Command, blocks, executable, python_block
from vehicle_link.bus import keys
from vehicle_link.bus.schema import (
    FormationCommand,
    Observation,
    StatusEvent,
    TargetEstimate,
    VehicleState,
    encode,
)
from vehicle_link.mission import reference

LANGUAGES = {"sh", "python", "toml", "text", "mermaid"}
#: The guide's placeholders and what the test puts in their place (FOLDER: per command).
PLACEHOLDERS = {"DEVICE": "/dev/ttyUSB0", "HOST": "10.0.0.1"}
#: Subcommands cheap enough to run for real (sim: only short runs).
RUN = {"scenarios", "check", "keys", "sim", "plot"}
SIM_MAX_DURATION = 5.0
WALKED = guide.walked()


def substitute(text: str, folder: Path) -> str:
    for name, value in {**PLACEHOLDERS, "FOLDER": str(folder)}.items():
        text = re.sub(rf"\b{name}\b", value, text)
    return text


# --- fixtures: a `swarm sim` folder and a flight folder ----------------------------------------
@pytest.fixture(scope="module")
def sim_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sim") / "paper-1"
    assert cli.main(["sim", "paper-1", "--duration", "2", "--out", str(folder)]) == 0
    return folder


def _write_tlog(path: Path) -> None:
    """A short tlog as pymavlink writes them: 8-byte big-endian µs stamp, then the frame."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        for i in range(5):
            stamp = struct.pack(">Q", 1_700_000_000_000_000 + i * 50_000)
            heartbeat = mav.heartbeat_encode(2, 3, 217, 4, 4)
            position = mav.global_position_int_encode(
                i * 50, 473977420, 85455940, 498000, 10000, 0, 0, 0, 0
            )
            setpoint = mav.set_position_target_local_ned_encode(
                i * 50, 1, 1, 1, 0b110000000111, 0, 0, 0, 1.0, 0.5, 0.0, 0, 0, 0, 0, 0
            )
            for msg in (heartbeat, position, setpoint):
                f.write(stamp + msg.pack(mav))


@pytest.fixture(scope="module")
def flight_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flight folder with a bus.jsonl written by the ground station's recorder (ending in
    a cut line, as a killed process leaves it) and a tlog."""
    folder = tmp_path_factory.mktemp("flight")
    mission = "paper-1"
    recorder = BusRecorder(folder, mission)
    recorder.on_presence(keys.vehicle_presence(mission, 1), True)
    for seq in range(1, 4):
        t = 1_700_000_000.0 + seq * 0.1
        state = VehicleState(1, t, seq, (1.0, 2.0, 10.0), (0.1, 0.0, 0.0), "ardupilot", "GUIDED",
                             True, "flying", 0.9)  # fmt: skip
        recorder.on_payload(keys.vehicle(mission, 1, "state"), encode(state))
        obs = Observation(1, t, seq, (0.2, 0.1), 0.5)
        recorder.on_payload(keys.vehicle(mission, 1, "observation"), encode(obs))
        estimate = TargetEstimate(t, seq, (0.0, 0.0, 0.0, 0.0), tuple([0.1] * 16), "confirmed")
        recorder.on_payload(keys.target_estimate(mission), encode(estimate))
        command = FormationCommand(t, seq, (1.5, 0.0, 10.0), (0.0, 1.5, 0.0), (-1.5, 0.0, 0.0),
                                   (1,), 2.0, 5.0, 5.0, 3.0)  # fmt: skip
        recorder.on_payload(keys.formation_command(mission), encode(command))
    event = StatusEvent(1, 1_700_000_001.0, 4, "flying", "formation command fresh")
    recorder.on_payload(keys.vehicle(mission, 1, "status"), encode(event))
    recorder.on_payload(keys.vehicle(mission, 1, "state"), b"\x00garbage")
    recorder.close()
    with (folder / "bus.jsonl").open("a", encoding="utf-8") as f:
        f.write('{"rx": 1700000002.0, "key": "swarm/paper-1/vehi')
    _write_tlog(folder / "tlogs" / "vehicle-1.tlog")
    return folder


# --- the guide's shape ---------------------------------------------------------------------------
def test_the_guide_has_its_pages_and_the_readme_links_it() -> None:
    names = {p.name for p in PAGES}
    for name in ("index.md", "quick-start.md", "architecture.md", "mission-reference.md",
                 "autopilots.md", "across-machines.md", "safety.md", "logs.md",
                 "troubleshooting.md"):  # fmt: skip
        assert name in names
    assert "docs/index.md" in (ROOT / "README.md").read_text(encoding="utf-8")
    index = (DOCS / "index.md").read_text(encoding="utf-8")
    for name in names - {"index.md"}:
        assert f"]({name})" in index, f"index.md does not link {name}"


def test_every_fenced_block_has_a_checked_language() -> None:
    for page in PAGES:
        for language, _ in blocks(page):
            assert language in LANGUAGES, f"{page.name}: a ```{language} block is not checked"


def test_the_architecture_draws_the_import_graph_as_it_is() -> None:
    """docs/architecture.md's only ```mermaid block is the layer graph the tree has today
    (docs/import_graph.py), and no module imports a layer above its own."""
    import_graph = _import_graph()
    drawn = [text for page in PAGES for language, text in blocks(page) if language == "mermaid"]
    assert drawn == [import_graph.mermaid(import_graph.edges())], (
        "docs/architecture.md: the import graph is stale; redraw it with "
        "`python docs/import_graph.py`"
    )
    assert import_graph.upward(import_graph.edges()) == []


def _import_graph() -> types.ModuleType:
    spec = importlib.util.spec_from_file_location("import_graph", DOCS / "import_graph.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_relative_links_resolve() -> None:
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    for page in PAGES:
        for target in link.findall(page.read_text(encoding="utf-8")):
            if "://" not in target:
                assert (page.parent / target).exists(), f"{page.name}: broken link {target}"


def test_commands_were_found() -> None:
    swarm = [c for c in COMMANDS if c.language == "sh" and c.text.startswith("swarm ")]
    assert len(swarm) > 30
    subs = {shlex.split(c.text)[1] for c in swarm}
    assert {"scenarios", "sim", "check", "keys", "agent", "gcs", "router", "doctor"} <= subs


# --- every command -------------------------------------------------------------------------------
def _parse(argv: list[str]) -> None:
    try:
        cli.build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse refused it
        pytest.fail(f"swarm {shlex.join(argv)}: refused by the command line ({exc.code})")


def _help(argv: list[str]) -> None:
    sub = argv[:2] if argv[0] == "keys" else argv[:1]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        cli.build_parser().parse_args([*sub, "--help"])
    assert exc.value.code == 0 and "usage: swarm" in out.getvalue()


def _should_run(argv: list[str]) -> bool:
    if argv[0] not in RUN:
        return False
    if argv[0] == "sim":
        args = cli.build_parser().parse_args(argv)
        return args.duration is not None and args.duration <= SIM_MAX_DURATION
    return True


def _swarm(
    command: Command,
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _parse(argv)
    _help(argv)
    if not _should_run(argv):
        _walked(command)
        return
    if argv[0] == "check" and not (ROOT / "gcs" / "check_command.py").exists():
        pytest.skip("swarm check is not there yet")
    monkeypatch.chdir(tmp_path)
    status = cli.main(argv)
    out = capsys.readouterr()
    assert status == 0, f"swarm {shlex.join(argv)}: exit {status}\n{out.out}\n{out.err}"
    if argv[0] == "scenarios":
        assert "paper-1" in out.out
    if argv[0] == "plot":
        args = cli.build_parser().parse_args(argv)
        figure = Path(args.out) if args.out else Path(args.folder) / "figure.png"
        assert figure.stat().st_size > 0


def _walked(command: Command) -> None:
    """A command not run here is run by the guide's walkthrough."""
    if (command.page, command.text) not in WALKED:
        pytest.fail(f"{command.id}: neither run here nor by tests/e2e/test_guide.py (tests.guide)")


def _mavlogdump(argv: list[str]) -> None:
    script = Path(executable(argv)[1])
    if not script.exists():
        pytest.skip("mavlogdump.py is not installed next to this Python")
    done = subprocess.run(executable(argv), check=False, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "GLOBAL_POSITION_INT" in done.stdout or "lat" in done.stdout


@pytest.mark.parametrize("command", COMMANDS, ids=[c.id for c in COMMANDS])
def test_command(
    command: Command,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    request: pytest.FixtureRequest,
) -> None:
    if command.language == "toml":
        _toml(command.text)
        return
    if command.language == "python":
        assert python_block(command, request.getfixturevalue("flight_folder")).strip()
        return
    words = shlex.split(command.text)
    words[0] = Path(words[0]).name
    if words[0] == "swarm" and words[1] == "plot":
        folder = request.getfixturevalue("sim_folder")
    elif words[0] == "mavlogdump.py":
        folder = request.getfixturevalue("flight_folder")
    else:
        folder = tmp_path / "flight"
    argv = shlex.split(substitute(shlex.join(words), folder))
    if argv[0] == "swarm":
        _swarm(command, argv[1:], tmp_path, monkeypatch, capsys)
    elif argv[0] == "mavlogdump.py":
        _mavlogdump(argv)
    elif argv[:3] == ["python", "-m", "vehicle_link.mission.reference"]:
        done = subprocess.run(
            [sys.executable, *argv[1:]],
            check=False,
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert done.returncode == 0 and done.stdout == reference.markdown()
    elif argv[0] == "make":
        _make(argv[1:])
    elif argv[:2] == ["pip", "install"]:
        # run by test_packaging.test_pip_install_in_a_checkout_gives_a_working_swarm
        assert list(test_packaging.SOURCE_INSTALL[: len(argv) - 1]) == argv[1:], argv
    else:
        pytest.fail(f"{command.page}: `{command.text}` is not exercised by any test")


def makefile_recipes() -> dict[str, list[str]]:
    """Each Makefile target's recipe lines (continuations joined, `$(BIN)/` dropped)."""
    text = re.sub(r"\\\n\s*", " ", (ROOT / "Makefile").read_text(encoding="utf-8"))
    recipes: dict[str, list[str]] = {}
    for match in re.finditer(r"^([\w-]+):[^\n]*\n((?:\t[^\n]*\n?)*)", text, re.MULTILINE):
        lines = [line.strip().replace("$(BIN)/", "") for line in match[2].splitlines()]
        recipes[match[1]] = [line for line in lines if line]
    return recipes


def _make(targets: list[str]) -> None:
    """`make demo` runs the quick start's `swarm up` exactly (test_guide runs that command),
    `make test` runs pytest; both are also run as they are by people and CI."""
    recipes = makefile_recipes()
    for target in targets:
        assert target in recipes, f"make {target}: no such target"
    if "demo" in targets:
        (up,) = guide.Pick(guide.QS, "swarm up").commands()
        assert recipes["demo"] == [up.text], recipes["demo"]
        assert ("quick-start.md", up.text) in WALKED
    if "test" in targets:
        assert recipes["test"][0].startswith("python -m pytest"), recipes["test"]


def _toml(text: str) -> None:
    keys_on_page = {
        (t.header.strip("[]") + "." if t.header != "top level" else "") + k.name
        for t in reference.tables()
        for k in t.keys
    }

    def walk(table: dict[str, object], prefix: str) -> None:
        for name, value in table.items():
            key = prefix + name
            assert key in keys_on_page or isinstance(value, dict), f"unknown key {key}"
            if isinstance(value, dict):
                walk(value, key + ".")

    walk(tomllib.loads(text), "")
