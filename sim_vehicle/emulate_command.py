"""`swarm emulate`: options, the endpoint table, and a clean stop on Ctrl-C / SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys
from pathlib import Path

from sim_vehicle.emulator import Emulator, EmulatorConfig
from sim_vehicle.flavours import FLAVOURS
from sim_vehicle.vehicle import VehicleOptions
from vehicle_link.clock import add_clock_arguments, clock_of, use_clock
from vehicle_link.errors import OptionError
from vehicle_link.fleet_options import add_keys_arguments, signing_keys
from vehicle_link.layouts import LAYOUTS
from vehicle_link.mission.loader import load_scenario
from vehicle_link.stop_signals import stop_event


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=int, help="number of vehicles (default: the scenario's, or 1)")
    p.add_argument(
        "--first",
        type=int,
        default=0,
        help="emulate the scenario's vehicles from index I on (0-based; default 0)",
    )
    p.add_argument("--scenario", help="scenario (name or path): origin, start positions, model")
    p.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument(
        "--base-port",
        type=int,
        help=f"first port (default {LAYOUTS['ardupilot'].base_port} TCP, vehicle i at "
        f"+{LAYOUTS['ardupilot'].stride} i, or {LAYOUTS['px4'].base_port} UDP for px4, "
        f"vehicle i at +{LAYOUTS['px4'].stride} i)",
    )
    p.add_argument("--bind", default="127.0.0.1", help="local address (default 127.0.0.1)")
    p.add_argument(
        "--speedup", type=float, default=1.0,
        help="simulated clock rate (default 1); with --clock-epoch the bus clock's too",
    )  # fmt: skip
    add_clock_arguments(p, speedup=False)
    p.add_argument("--ready-delay", type=float, default=3.0, help="s until arming is possible")
    p.add_argument(
        "--refuse-message-interval",
        action="store_true",
        help="answer SET_MESSAGE_INTERVAL with UNSUPPORTED, like old firmware (clients fall "
        "back to REQUEST_DATA_STREAM)",
    )
    add_keys_arguments(
        p,
        "keys folder of `swarm keys init` (needs --scenario): each vehicle signs with, and "
        "accepts only, its own key",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter's value at boot, as set on a real autopilot (repeatable)",
    )
    p.add_argument("--record", help="write targets' ground truth and camera reports (.npz)")
    p.add_argument(
        "--truth-log",
        type=Path,
        help="stream the ground truth (targets, vehicles) to this JSON Lines file as it runs",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the cameras (default 0)")
    p.add_argument(
        "--targets-wait-signal",
        action="store_true",
        help="targets wait at their start until the process gets SIGUSR1 (swarm up sends it "
        "when the formation starts)",
    )


def boot_params(flavour: str, settings: list[str]) -> dict[str, float]:
    """--param NAME=VALUE settings: each a parameter of the flavour, with a finite value
    (OptionError naming the setting otherwise)."""
    known = FLAVOURS[flavour].params
    params: dict[str, float] = {}
    for setting in settings:
        name, _, text = setting.partition("=")
        if name not in known:
            raise OptionError(f"--param: {setting!r}: {flavour} has no parameter {name!r}")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise OptionError(f"--param: {setting!r}: the value must be a finite number")
        params[name] = value
    return params


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    scenario = load_scenario(args.scenario) if args.scenario else None
    count = (
        args.count
        if args.count is not None
        else (max(scenario.n_vehicles - args.first, 1) if scenario else 1)
    )
    if count < 1:
        raise OptionError(f"--count: must be >= 1, got {count}")
    if scenario is not None and not 0 <= args.first < args.first + count <= scenario.n_vehicles:
        raise OptionError(
            f"--first {args.first} --count {count}: the vehicles must be within "
            f"{scenario.name}'s {scenario.n_vehicles} (0..{scenario.n_vehicles - 1})"
        )
    keys = signing_keys(args, scenario, range(args.first + 1, args.first + count + 1))
    own_keys = tuple(k for k in keys.values() if k is not None) if args.keys else ()
    try:
        return EmulatorConfig(
            count=count,
            first=args.first,
            flavour=args.flavour,
            base_port=args.base_port,
            bind=args.bind,
            speedup=args.speedup,
            signing_key=None if args.keys else next(iter(keys.values())),
            signing_keys=own_keys,
            scenario=scenario,
            vehicle=VehicleOptions(
                ready_delay=args.ready_delay,
                refuse_message_interval=args.refuse_message_interval,
                params=boot_params(args.flavour, args.param),
            ),
            seed=args.seed,
            record=bool(args.record),
            truth_log=args.truth_log,
            targets_wait=args.targets_wait_signal,
        )
    except ValueError as exc:
        raise OptionError.of(exc) from None


async def _main(config: EmulatorConfig, record: str | None) -> None:
    emulator = Emulator(config)
    stop = stop_event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, emulator.start_targets)
    await emulator.start()
    try:
        print(f"{'sysid':>5}  {'mode':<12} endpoint  ({config.flavour}, x{config.speedup:g})")
        for sysid, mode, url in emulator.table():
            print(f"{sysid:>5}  {mode:<12} {url}")
        print("emulating; Ctrl-C stops", flush=True)
        await emulator.serve(stop)
    finally:
        await emulator.close()
        for v in emulator.vehicles:
            c = v.counters
            if c.bad or c.unknown or c.unsigned:
                print(
                    f"vehicle {v.sysid}: input dropped: {c.bad} bad, {c.unknown} unknown, "
                    f"{c.unsigned} unsigned ({c.received} decoded)",
                    flush=True,
                )
        if record:
            emulator.world.record.save(record)
            print(f"wrote {record}", flush=True)
        print("stopped", flush=True)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.clock_epoch is not None:  # a sped-up run's process (vehicle_link.clock)
        try:
            use_clock(clock_of(args))
        except ValueError as exc:
            raise OptionError.of(exc) from None
    try:
        asyncio.run(_main(config, args.record))
    except OSError as exc:
        print(f"swarm emulate: error: {exc}", file=sys.stderr)
        return 1
    return 0
