"""The ground station's live terminal view (rich).

`render(snapshot, prompt)` is a pure function from a `StationSnapshot` to a renderable: one
row per vehicle (id, role, autopilot, mode, armed, link age = t - state t, position,
formation error = | |p - centre| - r_a |, battery, status), the target estimate (position,
velocity, track status, 1-σ ellipse semi-axes), the orbit error | |centre - target|_h - r_d |,
the members, the command rate, the bus drop counters and the latest status events. It fits
the width and height it is drawn in (`View`, `gcs.view_fit`): the vehicle ids and status,
the events and the key or question line always show. The refresh loop `run_live_view` only
takes snapshots, reads keys and draws. Mission frame (ENU, m, m/s), bus-clock times (s).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import sys
import termios
import tty
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime

import numpy as np
from rich.console import Console, ConsoleOptions, Group, RenderableType, RenderResult
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from gcs.keeping_up import RATE_FLOOR
from gcs.metrics import sphere_error
from gcs.operator_actions import (
    ACTION_KEYS,
    ALL_KEY,
    QUIT,
    QUIT_KEY,
    ActionLog,
    ActionPublisher,
    KeyPrompt,
    Tracked,
    addressed_ids,
    addressed_text,
    airborne,
    on_key,
    question,
    quit_question,
)
from gcs.station import GroundStation, StationSnapshot
from gcs.view_fit import EVENTS_MIN, fit_columns, fleet_cells
from vehicle_link.bus import keys
from vehicle_link.bus.schema import StatusEvent, VehicleState

REFRESH_HZ = 4.0
EVENTS_SHOWN = 8
DROPS_SHOWN = 4
LINK_STALE = 1.0  # s: a link age above this is shown in red
#: The vehicle table's columns, and the order they go in when the width is short (never
#: the id or the status).
COLUMNS = ("id", "role", "autopilot", "mode", "armed", "link age", "position x y z (m)",
           "form. err", "battery", "status")  # fmt: skip
DROPPED_FIRST = ("autopilot", "position x y z (m)", "form. err", "role", "battery", "armed",
                 "mode", "link age")  # fmt: skip


def _dash() -> Text:
    return Text("-", style="dim")


def _fmt(values: tuple[float, ...] | np.ndarray, width: int = 6) -> str:
    return " ".join(f"{float(v):{width}.1f}" for v in values)


def _clock(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).strftime("%H:%M:%S.%f")[:-5]


def known_ids(snap: StationSnapshot) -> list[int]:
    """Every vehicle id the station has heard of (state or presence), sorted."""
    return sorted({s.id for s in snap.states} | snap.present)


ROLE_STYLES = {"leader": "bold cyan", "member": "green"}


def _role(snap: StationSnapshot, vid: int) -> Text:
    role = snap.role(vid)
    return Text(role, style=ROLE_STYLES.get(role, "dim"))


def _status(status: str) -> Text:
    return Text(status, style="green" if status == "flying" else "")


def _vehicle_row(snap: StationSnapshot, vid: int, state: VehicleState | None) -> list[Text]:
    """The cells of COLUMNS for one vehicle."""
    if state is None:
        return [Text(str(vid)), _role(snap, vid), *[_dash()] * 7, Text("no state", "dim")]
    age = snap.t - state.t
    form = float(sphere_error(np.asarray(state.p), np.asarray(snap.centre), snap.r_a))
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
        _status(state.status),
    ]


def vehicles_table(snap: StationSnapshot, width: int | None = None, edges: bool = True) -> Table:
    """One row per vehicle, in the COLUMNS that fit `width` characters (None: all); without
    `edges`, the box's outer lines are left out (two lines fewer)."""
    states = {s.id: s for s in snap.states}
    rows = [_vehicle_row(snap, vid, states.get(vid)) for vid in known_ids(snap)]
    kept = list(range(len(COLUMNS)))
    if width is not None:
        widths = [
            max([len(name), *(row[i].cell_len for row in rows)]) for i, name in enumerate(COLUMNS)
        ]
        kept = fit_columns(widths, width, [COLUMNS.index(name) for name in DROPPED_FIRST])
    table = Table(title="vehicles", expand=True, title_justify="left", show_edge=edges)
    for i in kept:
        table.add_column(COLUMNS[i], no_wrap=True)
    for row in rows:
        table.add_row(*(row[i] for i in kept))
    return table


def fleet_text(snap: StationSnapshot, width: int, lines: int) -> Text:
    """Every vehicle as "id status" in `lines` lines under a title line (`fleet_cells`), for
    more vehicles than the table has lines for."""
    states = {s.id: s.status for s in snap.states}
    cells = [f"{vid} {states.get(vid, 'no state')}" for vid in known_ids(snap)]
    body = "\n".join(fleet_cells(cells, width, lines - 1))
    return Text.assemble(("vehicles", "italic"), " (id status)\n", body)


def orbit_error(snap: StationSnapshot) -> float | None:
    """| |centre - target|_h - r_d | (m) while the estimate is usable, else None."""
    est = snap.estimate
    if est is None or not est.usable:
        return None
    r_t = math.hypot(*(np.asarray(snap.centre[:2]) - est.position))
    return abs(r_t - snap.r_d)


def _track(snap: StationSnapshot) -> Text:
    status = snap.estimate.status.value if snap.estimate is not None else "none"
    return Text(status, style="green" if status == "confirmed" else "yellow")


def _orbit(snap: StationSnapshot) -> str:
    error = orbit_error(snap)
    return f"{error:.2f} m (r_d {snap.r_d:g} m)" if error is not None else "-"


def _guidance(snap: StationSnapshot) -> Text:
    guidance = snap.guidance
    if snap.search_radius is not None:
        guidance += f" (radius {snap.search_radius:.1f} m)"
    return Text(guidance, style="" if snap.guidance == "tracking" else "yellow")


def target_panel(snap: StationSnapshot) -> Panel:
    grid = Table.grid(padding=(0, 2))
    est = snap.estimate
    grid.add_row("track", _track(snap))
    if est is not None and math.isfinite(float(est.state[0])):
        major, minor, angle = est.position_ellipse()
        grid.add_row("position", f"{_fmt(est.position)} m")
        grid.add_row("velocity", f"{_fmt(est.velocity)} m/s  ({est.speed:.1f} m/s)")
        grid.add_row(
            "1-sigma ellipse", f"{major:.2f} x {minor:.2f} m at {math.degrees(angle):.0f}°"
        )
        grid.add_row("last fused", f"{est.age:.1f} s ago")
    grid.add_row("orbit error", _orbit(snap))
    grid.add_row("guidance", _guidance(snap))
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


def _members(snap: StationSnapshot) -> str:
    return f"N = {len(snap.members)} ({' '.join(str(m) for m in snap.members) or 'none'})"


def _dropped(snap: StationSnapshot) -> Text:
    dropped = sum(n for _, n in snap.drops)
    return Text(str(dropped), style="red" if dropped else "")


def formation_panel(snap: StationSnapshot) -> Panel:
    grid = Table.grid(padding=(0, 2))
    grid.add_row("members", _members(snap))
    grid.add_row("centre", f"{_fmt(snap.centre)} m")
    grid.add_row("commands", keeping_up_text(snap))
    grid.add_row("bus drops", _dropped(snap))
    for (key, reason), n in sorted(snap.drops, key=lambda d: -d[1])[:DROPS_SHOWN]:
        grid.add_row("", f"{n} x {key}: {reason}")
    return Panel(grid, title="formation", title_align="left")


def panels(snap: StationSnapshot) -> Table:
    """The target and formation panels side by side."""
    grid = Table.grid(expand=True)
    grid.add_column(ratio=1)
    grid.add_column(ratio=1)
    grid.add_row(target_panel(snap), formation_panel(snap))
    return grid


def summary_lines(snap: StationSnapshot) -> Group:
    """The panels' main facts in two lines, for a short terminal."""
    target = Text.assemble("target ", _track(snap), f" · orbit error {_orbit(snap)} · ")
    target.append_text(_guidance(snap))
    formation = Text.assemble(f"formation {_members(snap)} · ", keeping_up_text(snap))
    formation.append_text(Text.assemble(" · bus drops ", _dropped(snap)))
    for line in (target, formation):
        line.no_wrap, line.overflow = True, "ellipsis"
    return Group(target, formation)


def events_table(snap: StationSnapshot, shown: int = EVENTS_SHOWN) -> Table:
    table = Table(title="status events", expand=True, title_justify="left", show_edge=False)
    for name in ("time (UTC)", "vehicle", "status"):
        table.add_column(name, no_wrap=True)
    table.add_column("detail", overflow="ellipsis", no_wrap=True, ratio=1)
    for event in snap.events[-shown:] if shown else ():
        table.add_row(_clock(event.t), str(event.id), event.status, event.detail)
    return table


def alarms_line(snap: StationSnapshot) -> Text | None:
    """The active alarms (`gcs.alarms`) on one line, cut to the width; None without any."""
    if not snap.alarms:
        return None
    line = Text(f"ALARM ({len(snap.alarms)}): ", style="bold red")
    line.append(" · ".join(a.text for a in snap.alarms), style="red")
    line.no_wrap, line.overflow = True, "ellipsis"
    return line


def prompt_line(snap: StationSnapshot, prompt: KeyPrompt, keys_enabled: bool) -> Text:
    """The key lines (the actions for the selection; how to select, the id being typed and
    the latest outcome), or the pending question."""
    n_all = len(known_ids(snap))
    if prompt.pending == QUIT:
        return Text(quit_question(len(airborne(snap.states))), style="bold yellow")
    if prompt.pending is not None:
        ask = question(prompt.pending, prompt.selected, n_all, snap.mission)
        return Text(ask, style="bold yellow")
    if not keys_enabled:
        return Text("actions: `swarm action` (no keyboard here) · Ctrl-C quits", style="dim")
    bindings = " · ".join(f"{k} {a}" for k, a in ACTION_KEYS.items())
    whom = addressed_text(prompt.selected, n_all) if prompt.selected else "all vehicles"
    line = Text(f"keys: {bindings} · {QUIT_KEY} quit\n", style="dim")
    line.append(f"for {whom} · select: an id, Enter · {ALL_KEY} all", style="dim")
    if prompt.typed:
        line.append(f"   id {prompt.typed}_", style="bold")
    if prompt.message:
        line.append(f"   {prompt.message}", style="bold")
    line.no_wrap, line.overflow = True, "ellipsis"
    return line


@dataclass(frozen=True)
class View:
    """The whole view of one snapshot, laid out in the width it is drawn in and `height`
    lines (None: any): everything when it fits; else the panels shrink to `summary_lines`,
    the events to what is left (at least EVENTS_MIN), and the vehicle table, when even then
    too long, loses its edges, then gives way to `fleet_text`. The header (with the active
    alarms) and the key or question line always show."""

    snap: StationSnapshot
    prompt: KeyPrompt
    keys_enabled: bool = True
    height: int | None = None

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        snap, width, height = self.snap, options.max_width, self.height
        title = Text.assemble(
            ("swarm gcs ", "bold"),
            f"mission {snap.mission} · {_clock(snap.t)} UTC · {len(known_ids(snap))} vehicles",
        )
        alarms = alarms_line(snap)
        header = title if alarms is None else Group(title, alarms)
        line = prompt_line(snap, self.prompt, self.keys_enabled)
        table = vehicles_table(snap, width)
        if height is None:
            yield Group(header, table, panels(snap), events_table(snap), line)
            return

        def lines(*parts: RenderableType) -> int:
            unbounded = options.update(height=None)
            return sum(len(console.render_lines(p, unbounded, pad=False)) for p in parts)

        room = height - lines(header, line, events_table(snap, 0))  # less the events' rows
        summary = summary_lines(snap)
        fleet = fleet_text(snap, width, room - EVENTS_MIN - lines(summary))
        layouts: Sequence[tuple[RenderableType, RenderableType]] = (
            (table, panels(snap)),
            (table, summary),
            (vehicles_table(snap, width, edges=False), summary),
            (fleet, summary),
        )
        for vehicles, info in layouts:
            left = room - lines(vehicles, info)
            if left >= min(EVENTS_MIN, len(snap.events)):
                break
        shown = max(0, min(EVENTS_SHOWN, left))
        yield Group(header, vehicles, info, events_table(snap, shown), line)


def render(
    snap: StationSnapshot, prompt: KeyPrompt, keys_enabled: bool = True, height: int | None = None
) -> RenderableType:
    """The whole view for one snapshot in `height` lines (None: any) (pure): a `View`."""
    return View(snap, prompt, keys_enabled, height)


class LiveView:
    """The view's state: the action prompt and the outcomes of the requests it sent; keys
    go through `press`, `shown()` is the prompt to draw (the last request's outcomes in
    its message until another key changes it)."""

    def __init__(self, station: GroundStation, stop: asyncio.Event) -> None:
        self.station, self.stop = station, stop
        self.prompt = KeyPrompt()
        mission = station.config.scenario.name
        self.publisher = ActionPublisher(station.bus, mission, "swarm gcs")
        self.log = ActionLog()
        self._told: Tracked | None = None  # the request whose outcomes the message shows
        station.bus.subscribe(keys.vehicle(mission, "*", "status"), StatusEvent, self.log.on_status)

    def press(self, key: str) -> None:
        snap = self.station.snapshot()
        in_air = key == QUIT_KEY and bool(airborne(snap.states))
        self.prompt, action = on_key(self.prompt, key, airborne=in_air)
        self._told = None
        if action == QUIT:
            self.stop.set()
        elif action is not None:
            vehicles = self.prompt.selected
            request = self.publisher.send(action, vehicles)
            n = self.station.config.scenario.n_vehicles
            self._told = self.log.sent(request, addressed_ids(vehicles, known_ids(snap), n))
            message = f"sent {action} (request {request.seq})"  # its vehicles: on the line
            self.prompt = replace(self.prompt, message=message)

    def shown(self) -> KeyPrompt:
        if self._told is None or not self._told.outcomes:
            return self.prompt
        return replace(self.prompt, message=self._told.summary())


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
            snap = station.snapshot()
            live.update(render(snap, view.shown(), keys_enabled, console.height), refresh=True)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 1.0 / refresh)
