"""The user guide's commands as data, and the walkthrough that runs them for real.

The commands are those of the ```sh blocks of docs/*.md (tests/test_docs.py checks them
all). `SESSIONS` names, session by session, the commands that tests/e2e/test_guide.py
runs end to end; each is found on its page by what it starts with and holds (`Pick`), never
copied here, so the guide stays the source of truth.

`Loopback` puts a command on this machine: the guide's placeholders and its ports are
replaced, nothing else (see `Loopback.argv`); `Loopback.as_written` keeps the guide's ports,
for a session inside a network namespace of its own (SITL: the autopilots' ports are
fixed). `Session` runs remapped commands (inside its `host`, if it has one): the ones that
serve (emulate, router, gcs, agent, sitl, camera) as children, until a line says they are
ready; the others to completion.
"""

from __future__ import annotations

import contextlib
import io
import os
import pty
import re
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from gcs import cli
from tests.netns import Host
from tests.netutil import free_port, free_port_block
from tests.procs import Child, Group, swarm
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
#: The guide's bus port, and the most vehicles a layout port of the guide may address.
BUS_PORT, MAX_VEHICLES = 7447, 4
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)


# --- the guide's commands --------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    page: str
    language: str
    text: str
    block: int = 0  # index of its fenced block on the page

    @property
    def id(self) -> str:
        return f"{self.page}: {self.text[:70]}"

    @property
    def words(self) -> list[str]:
        return shlex.split(self.text)


def blocks(page: Path) -> list[tuple[str, str]]:
    """(language, body) of every fenced block of a page."""
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(page.read_text(encoding="utf-8"))]


def shell_commands(body: str) -> list[str]:
    """The commands of a sh block: continuation lines joined, comments and blanks dropped."""
    joined = re.sub(r"\\\n\s*", " ", body)
    out = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            out.append(shlex.join(words))
    return out


def all_commands() -> list[Command]:
    out = []
    for page in PAGES:
        for i, (language, body) in enumerate(blocks(page)):
            if language == "sh":
                out += [Command(page.name, "sh", c, i) for c in shell_commands(body)]
            elif language in ("python", "toml"):
                out.append(Command(page.name, language, body, i))
    return out


COMMANDS = all_commands()


@dataclass(frozen=True)
class Pick:
    """The one sh command of `page` that starts with the words of `start`, holds every
    string of `has` and none of `lacks`."""

    page: str
    start: str
    has: tuple[str, ...] = ()
    lacks: tuple[str, ...] = ()

    def commands(self) -> list[Command]:
        prefix = self.start.split()
        found = [
            c
            for c in COMMANDS
            if c.page == self.page
            and c.language == "sh"
            and c.words[: len(prefix)] == prefix
            and all(s in c.text for s in self.has)
            and not any(s in c.text for s in self.lacks)
        ]
        assert len(found) == 1, f"{self}: {len(found)} commands of the guide match"
        return found


@dataclass(frozen=True)
class Block:
    """Every sh command, in order, of the block that holds `pick`'s command."""

    pick: Pick

    def commands(self) -> list[Command]:
        (one,) = self.pick.commands()
        return [c for c in COMMANDS if c.page == one.page and c.block == one.block]


QS, LOGS, TS, AP, AM, SAFETY = (
    "quick-start.md", "logs.md", "troubleshooting.md", "autopilots.md", "across-machines.md",
    "safety.md",
)  # fmt: skip
EMULATE = Pick(QS, "swarm emulate", lacks=("--flavour",))
GCS = Pick(QS, "swarm gcs")

#: Session name -> the guide's commands it runs, in order (tests/e2e/test_guide.py).
SESSIONS: dict[str, tuple[Pick | Block, ...]] = {
    "quick-start": (
        EMULATE, GCS, Pick(QS, "swarm doctor"), Pick(QS, "swarm agent", lacks=("--layout",)),
        Pick(TS, "swarm action", has=("start",)), Pick(QS, "swarm action", has=("land",)),
    ),
    "launch-on-request": (EMULATE, GCS, Pick(TS, "swarm action", has=("arm-takeoff",))),
    "px4": (
        Pick(QS, "swarm emulate", has=("--flavour px4",)), GCS,
        Pick(QS, "swarm agent", has=("--layout px4",)),
    ),
    "logs": (
        EMULATE, Pick(LOGS, "swarm gcs"), Pick(LOGS, "swarm agent"), Pick(LOGS, "swarm replay"),
        Pick(LOGS, "swarm plot", lacks=("--out",)), Pick(LOGS, "swarm plot", has=("--out",)),
        Pick(LOGS, "mavlogdump.py", lacks=("csv",)), Pick(LOGS, "mavlogdump.py", has=("csv",)),
    ),
    "across-machines": (EMULATE, Block(Pick(AM, "swarm router", has=("tcp/",)))),
    "autopilots-links": (
        GCS,
        Pick(AP, "swarm agent", has=("tcp:",)),
        Pick(AP, "swarm agent", has=("udpin:",)),
        Pick(AP, "swarm agent", has=("DEVICE,921600", "--tlog-dir")),
        Pick(AP, "swarm agent", has=("DEVICE,57600",)),
        Pick(AP, "swarm doctor", has=("--signing-key",)),
        Pick(AP, "swarm agent", has=("--signing-key",)),
    ),
    "whole-system": (Pick(QS, "swarm sim", lacks=("--duration",)), Pick(QS, "swarm up")),
    "across-machines-keys": (
        Block(Pick(AM, "swarm keys init")),
        Pick(SAFETY, "swarm doctor", has=("--keys",)),
        Pick(AM, "swarm up", has=("--keys",)),
    ),
    # real autopilots, each session inside a network namespace of its own
    "sitl-ardupilot-up": (Pick(AP, "swarm up", has=("ardupilot-sitl",)),),
    "sitl-ardupilot": (Block(Pick(AP, "swarm sitl", has=("--autopilot ardupilot",))),),
    "sitl-px4-up": (Pick(AP, "swarm up", has=("px4-sitl",)),),
    "sitl-px4": (Block(Pick(AP, "swarm sitl", has=("--autopilot px4",))),),
}  # fmt: skip


def session_commands(name: str) -> list[Command]:
    return [c for step in SESSIONS[name] for c in step.commands()]


def walked() -> set[tuple[str, str]]:
    """(page, command) of every command of the guide that the walkthrough runs (a command
    that several pages show in the same words is run once for all)."""
    texts = {c.text for name in SESSIONS for c in session_commands(name)}
    return {(c.page, c.text) for c in COMMANDS if c.text in texts}


# --- on this machine -------------------------------------------------------------------------
def executable(words: list[str]) -> list[str]:
    """The argv that runs a guide command's words with this interpreter."""
    if words[0] == "swarm":
        return swarm(*words[1:])
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    if words[0] == "mavlogdump.py":
        return [sys.executable, str(Path(sys.executable).with_name("mavlogdump.py")), *words[1:]]
    raise ValueError(f"no interpreter for {words[0]}")


def _free_udp_block(span: int) -> int:
    return free_port_block(span, 1, socket.SOCK_DGRAM)


@dataclass
class Loopback:
    """Where one session's commands meet on 127.0.0.1: the bus port (for the guide's 7447),
    the first port of the ArduPilot layout (5760, vehicle i at +10 i) and of the PX4 layout
    (14540, vehicle i at +i; the emulator's own sockets at +40), FOLDER and DEVICE."""

    bus: int = field(default_factory=free_port)
    ardupilot: int = field(default_factory=lambda: free_port_block(4, 10))
    px4: int = field(default_factory=lambda: _free_udp_block(44))
    folder: Path | None = None
    device: str | None = None

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.bus}"

    @classmethod
    def as_written(cls, folder: Path | None = None) -> Loopback:
        """The guide's own ports, for a network namespace of the session's own, where they
        are free (SITL autopilots serve on fixed ports): only placeholders are replaced."""
        ardupilot, px4 = (LAYOUTS[layout][1] for layout in ("ardupilot", "px4"))
        return cls(bus=BUS_PORT, ardupilot=ardupilot, px4=px4, folder=folder)

    def port(self, layout: str, first: int = 0) -> int:
        """The port of the layout's vehicle `first` (0-based)."""
        base = self.ardupilot if layout == "ardupilot" else self.px4
        return base + LAYOUTS[layout][2] * first

    def _port(self, port: int) -> int:
        """This session's port for one of the guide's: the bus's, or a layout's vehicle's."""
        if port == BUS_PORT:
            return self.bus
        for layout, (_, default, stride) in LAYOUTS.items():
            if 0 <= port - default < stride * MAX_VEHICLES and (port - default) % stride == 0:
                return self.port(layout, (port - default) // stride)
        return port

    def argv(self, command: Command) -> list[str]:
        """The command's argv here: FOLDER, DEVICE and HOST (-> 127.0.0.1) replaced, every
        0.0.0.0 bound to 127.0.0.1, the bus port 7447 and the layouts' vehicle ports
        (5760 + 10 i, 14540 + i) replaced by this session's, and `--base-port` appended
        where an emulator, `agent --all` or a doctor uses its layout's default ports (the
        port of its first vehicle) and this session's differ from them."""
        text = command.text
        places = {"FOLDER": self.folder, "DEVICE": self.device, "HOST": "127.0.0.1"}
        for name, value in places.items():
            if re.search(rf"\b{name}\b", text):
                assert value is not None, f"{command.id}: no {name} in this session"
                text = re.sub(rf"\b{name}\b", str(value), text)
        text = text.replace("0.0.0.0", "127.0.0.1")
        text = re.sub(r"(?<=:)(\d+)\b", lambda m: str(self._port(int(m.group(1)))), text)
        words = shlex.split(text)
        layout_default = words[:2] == ["swarm", "emulate"] or words[:3] == [
            "swarm",
            "agent",
            "--all",
        ]
        layout_default |= words[:2] == ["swarm", "doctor"] and "--mavlink" not in words
        if layout_default and "--base-port" not in words:
            args = cli.build_parser().parse_args(words[1:])
            layout = getattr(args, "flavour", None) or args.layout
            _, default, stride = LAYOUTS[layout]
            port = self.port(layout, args.first)
            if port != default + stride * args.first:
                words += ["--base-port", str(port)]
        return words


def agent_ids(words: list[str]) -> list[int]:
    """The bus ids of the vehicles an agent command runs."""
    args = cli.build_parser().parse_args(words[1:])
    if not args.all:
        return [args.id or 1]
    n = load_scenario(args.mission).n_vehicles
    count = n - args.first if args.count is None else args.count
    return list(range(args.first + 1, args.first + count + 1))


#: s a serving command gets to say it is ready, a one-shot command to finish (shared cores).
READY, ONE_SHOT = 60.0, 150.0
#: The line of each serving command that says it serves: (stream, pattern).
SERVING = {
    "emulate": ("stdout", r"^emulating"),
    "router": ("stdout", r"^routing"),
    "gcs": ("stderr", r"on the bus, listening on"),
    "sitl": ("stdout", r"^running"),
    "camera": ("stdout", r"^cameras running"),
}


def _run(argv: list[str], timeout: float, answer: str | None) -> subprocess.CompletedProcess[str]:
    """Run to completion, its tables one row a line (a wide terminal's width); `answer` is
    typed ahead on a terminal given as its stdin."""
    env = {**os.environ, "COLUMNS": "200"}
    if answer is None:
        return subprocess.run(
            argv, capture_output=True, text=True, timeout=timeout, check=False, env=env
        )
    master, terminal = pty.openpty()
    try:
        os.write(master, answer.encode() + b"\n")  # the terminal keeps it until it is read
        return subprocess.run(
            argv, stdin=terminal, capture_output=True, text=True, timeout=timeout, check=False,
            env=env,
        )  # fmt: skip
    finally:
        os.close(terminal)
        os.close(master)


@dataclass
class Session:
    """Guide commands run on one `Loopback`, inside `host` if given (a network namespace:
    every command of the session runs there); the serving ones join `group` (stopped by
    Ctrl-C when its `processes` block ends)."""

    group: Group
    where: Loopback = field(default_factory=Loopback)
    host: Host | None = None

    def words(self, command: Command | list[str]) -> list[str]:
        """The words a command runs as here (a guide command remapped)."""
        return self.where.argv(command) if isinstance(command, Command) else command

    def argv(self, words: list[str]) -> list[str]:
        """The argv that runs a command's words here (inside the host, if any)."""
        argv = executable(words)
        return argv if self.host is None else self.host.exec(argv)

    def start(self, command: Command | list[str]) -> Child:
        """Start a serving command (a guide command, or words of the test's own) and wait
        until it serves: an agent until each of its vehicles is `ready`."""
        (child,) = self.start_all(command)
        return child

    def start_all(self, *commands: Command | list[str]) -> list[Child]:
        """Start serving commands side by side (as in separate terminals), then wait for
        each to serve."""
        started = [(self.group.start(self.argv(w)), w) for w in map(self.words, commands)]
        for child, words in started:
            if words[1] == "agent":
                for vid in agent_ids(words):
                    child.wait_for_match(rf"vehicle {vid}: \S+ -> ready\b", READY, "stderr")
            else:
                stream, pattern = SERVING[words[1]]
                child.wait_for_match(pattern, READY, stream)
        return [child for child, _ in started]

    def run(
        self, command: Command | list[str], extra: tuple[str, ...] = (), timeout: float = ONE_SHOT
    ) -> subprocess.CompletedProcess[str]:
        """Run a one-shot command (with `extra` words appended) to a zero exit status.
        `swarm action` without --yes asks on its terminal: it gets one, and the answer y."""
        words = [*self.words(command), *extra]
        asks = words[:2] == ["swarm", "action"] and "--yes" not in words
        done = _run(self.argv(words), timeout, "y" if asks else None)
        assert done.returncode == 0, (
            f"{shlex.join(words)}: exit {done.returncode}\n{done.stdout[-3000:]}\n"
            f"{done.stderr[-3000:]}"
        )
        return done


def python_block(command: Command, folder: Path) -> str:
    """Run a ```python block of the guide on a flight folder (its FOLDER); what it prints."""
    code = re.sub(r"\bFOLDER\b", str(folder), command.text)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f"{command.page} python block", "exec"), {"__name__": "docs"})
    return out.getvalue()
