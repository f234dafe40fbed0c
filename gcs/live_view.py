"""The ground station's live terminal view (rich).

`render(snapshot, prompt)` is a pure function from a `StationSnapshot` to a renderable: one
row per vehicle (id, role, autopilot, mode, armed, link age = t - state t, position,
formation error = | |p - centre| - r_a |, battery, status), the target estimate (position,
velocity, track status, 1-σ ellipse semi-axes), the orbit error | |centre - target|_h - r_d |,
the members, the command rate, the bus drop counters and the latest status events. The
refresh loop `run_live_view` only takes snapshots, reads keys and draws. Mission frame
(ENU, m, m/s), bus-clock times (s).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import sys
import termios
import tty
from collections.abc import Callable, Iterator
from datetime import UTC, datetime

import numpy as np
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gcs.keeping_up import RATE_FLOOR
from gcs.operator_actions import ACTION_KEYS, ActionPublisher, KeyPrompt, on_key, question
from gcs.station import GroundStation, StationSnapshot
from vehicle_link.bus.schema import VehicleState

REFRESH_HZ = 4.0
EVENTS_SHOWN = 8
DROPS_SHOWN = 4
LINK_STALE = 1.0  # s: a link age above this is shown in red
QUIT_KEY = "q"


def _dash() -> Text:
    return Text("-", style="dim")


def _fmt(values: tuple[float, ...] | np.ndarray, width: int = 6) -> str:
    return " ".join(f"{float(v):{width}.1f}" for v in values)


def _clock(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).strftime("%H:%M:%S.%f")[:-5]


def known_ids(snap: StationSnapshot) -> list[int]:
    """Every vehicle id the station has heard of (state or presence), sorted."""
    return sorted({s.id for s in snap.states} | snap.present)


def _role(snap: StationSnapshot, vid: int) -> Text:
    if vid == snap.leader:
        return Text("leader", style="bold cyan")
    if vid in snap.members:
        return Text("member", style="green")
    return Text("-" if vid in snap.present else "gone", style="dim")


def _vehicle_row(snap: StationSnapshot, vid: int, state: VehicleState | None) -> list[Text]:
    if state is None:
        return [Text(str(vid)), _role(snap, vid), *[_dash()] * 7, Text("no state", "dim")]
    age = snap.t - state.t
    rel = np.asarray(state.p) - np.asarray(snap.centre)
    form = abs(float(np.linalg.norm(rel)) - snap.r_a)
    battery = f"{100 * state.battery:.0f} %" if state.battery is not None else None
    return [
        Text(str(vid)),
        _role(snap, vid),
        Text(state.autopilot),
        Text(state.mode),
        Text("yes", "bold") if state.armed else Text("no", "dim"),
        Text(f"{age:.1f} s", style="red" if age > LINK_STALE else ""),
        Text(_fmt(state.p)),
        Text(f"{form:.2f} m") if vid in snap.members else _dash(),
        Text(battery) if battery else _dash(),
        Text(state.status, style="green" if state.status == "flying" else ""),
    ]


def vehicles_table(snap: StationSnapshot) -> Table:
    table = Table(title="vehicles", expand=True, title_justify="left")
    for name in ("id", "role", "autopilot", "mode", "armed", "link age"):
        table.add_column(name, no_wrap=True)
    table.add_column("position x y z (m)", no_wrap=True)
    for name in ("form. err", "battery", "status"):
        table.add_column(name, no_wrap=True)
    states = {s.id: s for s in snap.states}
    for vid in known_ids(snap):
        table.add_row(*_vehicle_row(snap, vid, states.get(vid)))
    return table


def orbit_error(snap: StationSnapshot) -> float | None:
    """| |centre - target|_h - r_d | (m) while the estimate is usable, else None."""
    est = snap.estimate
    if est is None or not est.usable:
        return None
    r_t = math.hypot(*(np.asarray(snap.centre[:2]) - est.position))
    return abs(r_t - snap.r_d)


def target_panel(snap: StationSnapshot) -> Panel:
    grid = Table.grid(padding=(0, 2))
    est = snap.estimate
    status = est.status.value if est is not None else "none"
    grid.add_row("track", Text(status, style="green" if status == "confirmed" else "yellow"))
    if est is not None and math.isfinite(float(est.state[0])):
        major, minor, angle = est.position_ellipse()
        grid.add_row("position", f"{_fmt(est.position)} m")
        grid.add_row("velocity", f"{_fmt(est.velocity)} m/s  ({est.speed:.1f} m/s)")
        grid.add_row(
            "1-sigma ellipse", f"{major:.2f} x {minor:.2f} m at {math.degrees(angle):.0f}°"
        )
        grid.add_row("last fused", f"{est.age:.1f} s ago")
    error = orbit_error(snap)
    grid.add_row("orbit error", f"{error:.2f} m (r_d {snap.r_d:g} m)" if error is not None else "-")
    guidance = snap.guidance
    if snap.search_radius is not None:
        guidance += f" (radius {snap.search_radius:.1f} m)"
    grid.add_row("guidance", Text(guidance, style="" if snap.guidance == "tracking" else "yellow"))
    return Panel(grid, title="target", title_align="left")


def keeping_up_text(snap: StationSnapshot) -> Text:
    """The command rate and what is sent, then whether the system keeps up: the rate under
    RATE_FLOOR of the configured one (the station itself fell behind), and the control
    steps the agents have missed so far (their `missed`: late loops, not lost messages)."""
    text = Text(f"{snap.command_rate:.1f} Hz, {snap.commands_sent} sent")
    if snap.command_rate < RATE_FLOOR * snap.rate:
        text.append(f" · behind: under {RATE_FLOOR:.0%} of {snap.rate:g} Hz", style="bold red")
    late = sum(state.missed for state in snap.states)
    if late:
        text.append(f" · {late} agent steps late", style="yellow")
    return text


def formation_panel(snap: StationSnapshot) -> Panel:
    grid = Table.grid(padding=(0, 2))
    members = " ".join(str(m) for m in snap.members) or "none"
    grid.add_row("members", f"N = {len(snap.members)} ({members})")
    grid.add_row("centre", f"{_fmt(snap.centre)} m")
    grid.add_row("commands", keeping_up_text(snap))
    dropped = sum(n for _, n in snap.drops)
    grid.add_row("bus drops", Text(str(dropped), style="red" if dropped else ""))
    for (key, reason), n in sorted(snap.drops, key=lambda d: -d[1])[:DROPS_SHOWN]:
        grid.add_row("", f"{n} x {key}: {reason}")
    return Panel(grid, title="formation", title_align="left")


def events_table(snap: StationSnapshot) -> Table:
    table = Table(title="status events", expand=True, title_justify="left", show_edge=False)
    for name in ("time (UTC)", "vehicle", "status"):
        table.add_column(name, no_wrap=True)
    table.add_column("detail", overflow="ellipsis", no_wrap=True, ratio=1)
    for event in snap.events[-EVENTS_SHOWN:]:
        table.add_row(_clock(event.t), str(event.id), event.status, event.detail)
    return table


def prompt_line(snap: StationSnapshot, prompt: KeyPrompt, keys_enabled: bool) -> Text:
    if prompt.pending is not None:
        n_all = len(known_ids(snap))
        return Text(question(prompt.pending, (), n_all, snap.mission), style="bold yellow")
    if not keys_enabled:
        return Text("actions: `swarm action` (no keyboard here) · Ctrl-C quits", style="dim")
    bindings = " · ".join(f"{k} {a}" for k, a in ACTION_KEYS.items())
    line = Text(f"keys (all vehicles): {bindings} · {QUIT_KEY} quit", style="dim")
    if prompt.message:
        line.append(f"   {prompt.message}", style="bold")
    return line


def render(snap: StationSnapshot, prompt: KeyPrompt, keys_enabled: bool = True) -> RenderableType:
    """The whole view for one snapshot (pure)."""
    header = Text.assemble(
        ("swarm gcs ", "bold"),
        f"mission {snap.mission} · {_clock(snap.t)} UTC · {len(known_ids(snap))} vehicles",
    )
    panels = Table.grid(expand=True)
    panels.add_column(ratio=1)
    panels.add_column(ratio=1)
    panels.add_row(target_panel(snap), formation_panel(snap))
    return Group(
        header,
        vehicles_table(snap),
        panels,
        events_table(snap),
        prompt_line(snap, prompt, keys_enabled),
    )


class LiveView:
    """The view's state: the action prompt; keys go through `press`."""

    def __init__(self, station: GroundStation, stop: asyncio.Event) -> None:
        self.station, self.stop = station, stop
        self.prompt = KeyPrompt()
        self.publisher = ActionPublisher(station.bus, station.config.scenario.name, "swarm gcs")

    def press(self, key: str) -> None:
        if key == QUIT_KEY and self.prompt.pending is None:
            self.stop.set()
            return
        self.prompt, action = on_key(self.prompt, key)
        if action is not None:
            request = self.publisher.send(action)
            self.prompt = KeyPrompt(message=f"sent {action} to all (request {request.seq})")


@contextlib.contextmanager
def _keyboard(on_char: Callable[[str], None]) -> Iterator[bool]:
    """Feed single key presses of a terminal stdin to on_char on the loop (cbreak mode,
    restored on exit); yields False, doing nothing, when stdin is not a terminal."""
    try:
        fd = sys.stdin.fileno()
    except (AttributeError, OSError, ValueError):  # no stdin, or not a real file
        fd = -1
    if fd < 0 or not os.isatty(fd):
        yield False
        return
    loop = asyncio.get_running_loop()
    saved = termios.tcgetattr(fd)

    def readable() -> None:
        for char in os.read(fd, 64).decode(errors="ignore"):
            on_char(char)

    try:
        tty.setcbreak(fd)
        loop.add_reader(fd, readable)
        yield True
    finally:
        loop.remove_reader(fd)
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


async def run_live_view(
    station: GroundStation, stop: asyncio.Event, console: Console, refresh: float = REFRESH_HZ
) -> None:
    """Draw the view `refresh` times a second until stop is set (q sets it)."""
    view = LiveView(station, stop)
    with (
        _keyboard(view.press) as keys_enabled,
        Live(console=console, screen=True, auto_refresh=False) as live,
    ):
        while not stop.is_set():
            live.update(render(station.snapshot(), view.prompt, keys_enabled), refresh=True)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 1.0 / refresh)
