"""`swarm doctor --mission M`: a preflight check of every vehicle link of a mission and of
the bus, printed as a table of pass / warn / fail (or JSON with --json).

The vehicles are the ones `swarm agent` would fly: the mission's vehicles on a SITL/emulator
layout (`--layout`, `--base-port`, `--first`, `--count`, as `swarm agent --all`), or each
`--mavlink CONN [--id I]` given; with `--keys DIR` each link signs with its vehicle's key and
the bus probe is a TLS session with the first vehicle's certificate. Each link is opened
with the agent's own `MavlinkLink`, the autopilot detected from its HEARTBEAT, the streams
asked for as the agent asks for them; then the doctor only listens and reads:
AUTOPILOT_VERSION, GPS_RAW_INT and the estimator report through MAV_CMD_REQUEST_MESSAGE,
the failsafe parameters through PARAM_REQUEST_READ. It never switches a mode, arms, or
sends a setpoint: it never moves a vehicle. The checks themselves are `vehicle_link.doctor`.

Exit status: 0 nothing failed, 1 some check failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from dataclasses import dataclass, fields
from typing import Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

from vehicle_link.agent import STREAMS
from vehicle_link.autopilot import Autopilot
from vehicle_link.bus import keys
from vehicle_link.bus.options import add_bus_arguments
from vehicle_link.bus.schema import MAX_ID, FormationCommand, VehicleState, bus_clock, decode
from vehicle_link.bus.zenoh_io import Bus, BusConfig
from vehicle_link.clock import clock
from vehicle_link.doctor import (
    ESTIMATOR_MESSAGE,
    FAILSAFE_PARAMS,
    POSITION_GAIN_PARAM,
    BusProbe,
    Check,
    Needs,
    Status,
    VehicleProbe,
    bus_checks,
    counts,
    exit_status,
    measured_rate,
    profile_of,
    report,
    vehicle_checks,
)
from vehicle_link.errors import OptionError
from vehicle_link.failsafe import FailsafeParams
from vehicle_link.fleet_options import (
    add_keys_arguments,
    add_layout_arguments,
    keyed_bus,
    layout_urls,
    signing_keys,
)
from vehicle_link.fleet_secrets import vehicle_identity
from vehicle_link.mavlink_io import (
    MAV_RESULT_ACCEPTED,
    RESULT_TIMEOUT,
    LinkConfig,
    MavlinkLink,
    Message,
)
from vehicle_link.mission.loader import load_scenario
from vehicle_link.mission.schema import Scenario

#: Seconds over which the stream rates (and the bus) are measured.
WINDOW = 2.0
#: Seconds after asking for the streams before measuring (the first ones settle).
SETTLE = 0.3
#: Seconds to wait for one reply (a requested message, a parameter), and how many tries.
REPLY_TIMEOUT = 1.0
TRIES = 3
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
MSG_AUTOPILOT_VERSION, MSG_GPS_RAW_INT = 148, 24
#: The message names of the streams the agent asks for and the doctor measures.
MEASURED = {33: "GLOBAL_POSITION_INT", 1: "SYS_STATUS"}


@dataclass(frozen=True)
class Target:
    """One vehicle to check: its bus id and link."""

    vehicle_id: int
    link: LinkConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission", "--scenario", dest="mission", required=True, help="scenario or mission file"
    )
    add_layout_arguments(p, "without --mavlink")
    p.add_argument(
        "--mavlink",
        action="append",
        default=[],
        metavar="CONN",
        help="a vehicle's connection string, as for `swarm agent` (repeatable)",
    )
    p.add_argument(
        "--id",
        dest="ids",
        type=int,
        action="append",
        default=[],
        metavar="I",
        help="the bus id of each --mavlink, in order (default 1, 2, ...)",
    )
    p.add_argument(
        "--rate", type=float, help="the agents' control rate, Hz (default: the mission's)"
    )
    add_keys_arguments(p)
    p.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="s to wait for each vehicle's heartbeat and for the bus (default 5)",
    )
    add_bus_arguments(p)
    p.add_argument("--json", action="store_true", help="print the checks as JSON")


def targets_of(args: argparse.Namespace, scenario: Scenario) -> list[Target]:
    """The links to check: the agents' connection strings (OptionError on bad input)."""
    if args.mavlink:
        ids = args.ids or list(range(1, len(args.mavlink) + 1))
        if len(ids) != len(args.mavlink):
            raise OptionError(
                f"--id: give one per --mavlink ({len(args.mavlink)}), got {len(args.ids)}"
            )
        pairs = list(zip(ids, args.mavlink, strict=True))
    else:
        if args.ids:
            raise OptionError("--id: only with --mavlink")
        pairs = layout_urls(args, scenario)
    seen: set[int] = set()
    for vid, _ in pairs:
        if not 1 <= vid <= MAX_ID or vid in seen:
            raise OptionError(f"--id: vehicle ids are distinct, 1..{MAX_ID}, got {vid}")
        seen.add(vid)
    keys = signing_keys(args, scenario, [vid for vid, _ in pairs])
    targets = []
    for vid, url in pairs:
        try:
            targets.append(Target(vid, LinkConfig(url, signing_key=keys[vid])))
        except ValueError as exc:
            raise OptionError.of(exc) from None
    return targets


# --- one vehicle ---------------------------------------------------------------------------
async def _request(
    link: MavlinkLink, kind: str, msg_id: int, tries: int = TRIES
) -> tuple[Message | None, int]:
    """Ask for one message with MAV_CMD_REQUEST_MESSAGE: the message (or the last one that
    came streamed; None if neither) and the command's MAV_RESULT."""
    waiter = link.expect(kind, lambda m: True)
    result = await link.command(
        MAV_CMD_REQUEST_MESSAGE, float(msg_id), retries=tries, timeout=REPLY_TIMEOUT
    )
    wait = REPLY_TIMEOUT if result == MAV_RESULT_ACCEPTED else 0.0
    return await link.wait_expected(waiter, wait) or link.last.get(kind), result


async def _read_param(link: MavlinkLink, name: str, tries: int) -> tuple[float, int] | None:
    """One parameter read back with PARAM_REQUEST_READ: (wire value, MAV_PARAM_TYPE)."""
    target = link.target_system
    if target is None:
        return None
    for _ in range(tries):
        waiter = link.expect("PARAM_VALUE", lambda m: m.param_id == name)
        link.send(link.mav.param_request_read_encode(target, 1, name.encode(), -1))
        reply = await link.wait_expected(waiter, REPLY_TIMEOUT)
        if reply is not None:
            return float(reply.param_value), int(reply.param_type)
    return None


async def _measure(link: MavlinkLink, names: list[str], window: float) -> dict[str, float | None]:
    """The rate (Hz) of each message over `window` s."""
    times: dict[str, list[float]] = {name: [] for name in names}
    recording = True

    def record(msg: Message) -> None:
        if recording:
            times[msg.get_type()].append(clock().monotonic())

    for name in names:
        link.subscribe(name, record)
    await clock().sleep(window)
    recording = False
    return {name: measured_rate(t) for name, t in times.items()}


async def probe_vehicle(target: Target, needs: Needs, timeout: float) -> VehicleProbe:
    """Everything one vehicle link delivers to the doctor (never raises for a link problem:
    that is a finding)."""
    config = target.link
    probe = VehicleProbe(target.vehicle_id, config.url, key_given=config.signing_key is not None)
    link = MavlinkLink(config)
    started = clock().monotonic()
    try:
        await link.open()
    except OSError as exc:
        probe.open_error = exc.strerror or str(exc)
        return probe
    try:
        heartbeat = await link.wait_autopilot(timeout)
        probe.waited = round(clock().monotonic() - started, 1) if heartbeat else timeout
        probe.bad_frames = link.received["BAD_DATA"]
        if heartbeat is None:
            return probe
        probe.heartbeat, probe.sysid = heartbeat, heartbeat.get_srcSystem()
        probe.heartbeat_signed = bool(heartbeat.get_header().incompat_flags & 1)
        probe.signature_verified = bool(getattr(heartbeat, "_signed", False))
        profile = profile_of(heartbeat)
        await _version(link, probe)
        if profile is not None:
            await _telemetry(link, profile(link), probe, needs)
        probe.bad_frames = link.received["BAD_DATA"]
        return probe
    finally:
        await link.close()


async def _version(link: MavlinkLink, probe: VehicleProbe) -> None:
    version, result = await _request(link, "AUTOPILOT_VERSION", MSG_AUTOPILOT_VERSION)
    if version is None and result != RESULT_TIMEOUT:  # an older autopilot: the old command
        waiter = link.expect("AUTOPILOT_VERSION", lambda m: True)
        result = await link.command(MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
        wait = REPLY_TIMEOUT if result == MAV_RESULT_ACCEPTED else 0.0
        version = await link.wait_expected(waiter, wait)
    probe.version, probe.commands["AUTOPILOT_VERSION"] = version, result


async def _telemetry(
    link: MavlinkLink, autopilot: Autopilot, probe: VehicleProbe, needs: Needs
) -> None:
    """The streams asked for as the agent asks for them (unless commands go unanswered),
    measured while the parameters are read; then the GPS and estimator reports."""
    tries = TRIES if probe.commands_answered else 1  # no need to wait 3 s for each
    if probe.commands_answered:
        ids = {name: msg_id for msg_id, name in MEASURED.items()}
        rates = {**STREAMS, **{ids[name]: hz for name, hz in needs.rates.items()}}
        results = await autopilot.request_streams(rates)
        probe.streams_asked = True
        for msg_id, result in results.items():
            probe.commands[f"SET_MESSAGE_INTERVAL {msg_id}"] = result
            if msg_id in MEASURED:
                probe.stream_results[MEASURED[msg_id]] = result
        await clock().sleep(SETTLE)
    names = [name for row in FAILSAFE_PARAMS.get(autopilot.name, ()) for name in row]
    if needs.anchor is not None and autopilot.name in POSITION_GAIN_PARAM:
        names.append(POSITION_GAIN_PARAM[autopilot.name])
    measuring = asyncio.create_task(_measure(link, list(needs.rates), WINDOW))
    values = await asyncio.gather(*(_read_param(link, name, tries) for name in names))
    probe.rates, probe.window = await measuring, WINDOW
    probe.params = dict(zip(names, values, strict=True))
    kind, msg_id = ESTIMATOR_MESSAGE.get(autopilot.name, ("", 0))
    if not probe.commands_answered:  # what streamed by itself, if anything
        probe.gps, probe.estimator = link.last.get("GPS_RAW_INT"), link.last.get(kind)
    else:  # one at a time: their COMMAND_ACKs differ only by the message asked for
        probe.gps, probe.commands["GPS_RAW_INT"] = await _request(
            link, "GPS_RAW_INT", MSG_GPS_RAW_INT
        )
        if kind:
            probe.estimator, probe.commands[kind] = await _request(link, kind, msg_id)
    probe.sys_status = link.last.get("SYS_STATUS")


# --- the bus -------------------------------------------------------------------------------
@dataclass(frozen=True)
class _ProbeBusConfig(BusConfig):
    """The bus settings with a client that gives up connecting after `timeout` s."""

    timeout: float = 5.0

    def to_zenoh(self) -> Any:
        config = super().to_zenoh()
        if json.loads(config.get_json("mode")) == "client":
            config.insert_json5("connect/timeout_ms", json.dumps(int(self.timeout * 1e3)))
        return config


async def probe_bus(config: BusConfig, mission: str, timeout: float) -> BusProbe:
    """The session, the ground station's presence and the clocks, over WINDOW s."""
    probe = BusProbe(endpoints=config.connect or config.listen, window=WINDOW)
    settings = {f.name: getattr(config, f.name) for f in fields(BusConfig)}
    try:
        bus = Bus(_ProbeBusConfig(**settings, timeout=timeout))
        await bus.__aenter__()
    except Exception as exc:  # zenoh.ZError and friends: a finding, not a crash
        probe.error = str(exc).split(" at ")[0]
        return probe
    try:
        info = bus.session.info
        probe.routers, probe.peers = len(list(info.routers_zid())), len(list(info.peers_zid()))

        def on_presence(_key: str, alive: bool) -> None:
            probe.gcs_present = probe.gcs_present or alive

        def on_command(_key: str, command: FormationCommand) -> None:
            probe.command_offsets.append((command.t - bus_clock()) * 1e3)

        def on_state(key: str, payload: bytes) -> None:
            now = bus_clock()
            with contextlib.suppress(ValueError):
                state = decode(payload, VehicleState)
                probe.state_offsets.setdefault(state.id, []).append((state.t - now) * 1e3)

        bus.watch_presence(keys.gcs_presence(mission), on_presence)
        bus.subscribe(keys.formation_command(mission), FormationCommand, on_command)
        bus.subscribe_raw(keys.vehicle(mission, "*", "state"), on_state)
        await clock().sleep(WINDOW)
    finally:
        await asyncio.to_thread(bus.close)
    return probe


# --- the command ---------------------------------------------------------------------------
def needs_of(scenario: Scenario, rate: float | None) -> Needs:
    """The rates the agent asks for (as `Agent._connect` does), its t_cmd, and the
    mission's formation as flown."""
    control = rate or scenario.formation.setpoint_rate
    return Needs(
        rates={
            "GLOBAL_POSITION_INT": max(STREAMS[33], control),
            "SYS_STATUS": STREAMS[1],
        },
        control_rate=control,
        t_cmd=FailsafeParams().t_cmd,
        stiffness=scenario.flown_gains().radial_stiffness,
        vehicle_profile=scenario.vehicle.profile,
        anchor=scenario.vehicle.anchor,
    )


async def diagnose(
    targets: list[Target],
    needs: Needs,
    bus_config: BusConfig | None,
    mission: str,
    timeout: float,
) -> list[Check]:
    """Every check of every vehicle and of the bus (the vehicles and the bus in parallel)."""
    bus_task = probe_bus(bus_config, mission, timeout) if bus_config is not None else None
    vehicles = [probe_vehicle(t, needs, timeout) for t in targets]
    results = await asyncio.gather(*vehicles, *([bus_task] if bus_task else []))
    probes: list[VehicleProbe] = [r for r in results if isinstance(r, VehicleProbe)]
    bus = next((r for r in results if isinstance(r, BusProbe)), None)
    rows = [row for probe in probes for row in vehicle_checks(probe, needs)]
    return rows + bus_checks(bus, mission, needs.t_cmd)


_STYLE = {Status.PASS: "green", Status.WARN: "yellow", Status.FAIL: "bold red"}


def print_table(checks: list[Check], mission: str, console: Console) -> None:
    table = Table(title=f"swarm doctor: mission {mission}")
    for column in ("vehicle", "check", "result", "detail"):
        table.add_column(column)
    for i, check in enumerate(checks):
        first = i == 0 or checks[i - 1].vehicle != check.vehicle
        last = i == len(checks) - 1 or checks[i + 1].vehicle != check.vehicle
        table.add_row(
            str(check.vehicle) if first else "",
            check.name,
            Text(check.status.value, style=_STYLE[check.status]),
            Text(check.detail),
            end_section=last,
        )
    console.print(table)
    tally = counts(checks)
    console.print(f"{tally['pass']} pass, {tally['warn']} warn, {tally['fail']} fail")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.mission)
    targets = targets_of(args, scenario)
    if not args.timeout > 0:
        raise OptionError(f"--timeout: must be > 0 s, got {args.timeout}")
    if args.rate is not None and not args.rate > 0:
        raise OptionError(f"--rate: must be > 0 Hz, got {args.rate}")
    bus_config = None
    if args.zenoh_connect or args.zenoh_listen or args.zenoh_config:
        try:
            bus_config = keyed_bus(args, vehicle_identity(targets[0].vehicle_id))
        except ValueError as exc:
            raise OptionError.of(exc) from None
    needs = needs_of(scenario, args.rate)
    # pymavlink prints its TCP retries on stdout: keep stdout for the report.
    with contextlib.redirect_stdout(sys.stderr):
        checks = asyncio.run(diagnose(targets, needs, bus_config, scenario.name, args.timeout))
    urls = {t.vehicle_id: t.link.url for t in targets}
    if args.json:
        print(json.dumps(report(checks, scenario.name, urls), indent=2))
    else:
        print_table(checks, scenario.name, Console())
    return exit_status(checks)
