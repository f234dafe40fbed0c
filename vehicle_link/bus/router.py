"""`swarm router`: a Zenoh session in router mode, the meeting point of a swarm spread over
hosts. Agents on companion computers and the ground station connect to it as clients or
peers (`--zenoh-connect tcp/ROUTER:7447`); it forwards every key of the swarm bus between
them and keeps their liveliness tokens. Runs until Ctrl-C or SIGTERM (exit status 0).

The router's admin space is enabled read-only: it is where the router reads back the
locators it actually listens on (a 0.0.0.0 endpoint expands to every interface). A
`--zenoh-config` naming a TLS private key that group or others may access is refused
(exit status 2), as every key file is.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import zenoh

from vehicle_link.bus.zenoh_io import BusConfig, ZenohConfigError
from vehicle_link.errors import OptionError

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"
#: Seconds to wait for the router's own admin space to answer.
ADMIN_TIMEOUT = 2.0
#: Seconds a stopping router waits for its session to close (links that are gone hold it).
CLOSE_TIMEOUT = 5.0
#: The signals that stop the router.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def router_config(listen: tuple[str, ...], config_file: Path | None = None) -> zenoh.Config:
    """The Zenoh configuration of a router listening on `listen` (multicast scouting off:
    endpoints are explicit across hosts)."""
    config = BusConfig(mode="router", listen=listen, config_file=config_file).to_zenoh()
    config.insert_json5("adminspace/enabled", "true")
    config.insert_json5("adminspace/permissions", json.dumps({"read": True, "write": False}))
    return config


def locators(session: zenoh.Session) -> list[str]:
    """The locators the router listens on, from its admin space (empty if it is silent)."""
    found: list[str] = []
    replies: Any = session.get(f"@/{session.info.zid()}/router", timeout=ADMIN_TIMEOUT)
    for reply in replies:
        if reply.ok is not None:
            found.extend(json.loads(reply.ok.payload.to_string()).get("locators", []))
    return found


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="EP",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN})",
    )
    p.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 configuration file")


def run(args: argparse.Namespace) -> int:
    listen = tuple(args.listen) or (DEFAULT_LISTEN,)
    try:
        config = router_config(listen, args.zenoh_config)
    except ZenohConfigError as exc:
        raise OptionError.of(exc) from None
    except ValueError as exc:
        raise OptionError(f"--listen: {str(exc).partition(': ')[2]}") from None
    stopping = _stop_signals()
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        print(f"swarm router: error: cannot listen on {', '.join(listen)}: {exc}", file=sys.stderr)
        return 1
    try:
        print(f"router {session.info.zid()} listening on:")
        for locator in locators(session) or list(listen):
            print(f"  {locator}")
        print("routing; Ctrl-C stops", flush=True)
        os.read(stopping, 1)
    finally:
        closer = threading.Thread(target=_close, args=(session,), daemon=True)
        closer.start()
        closer.join(CLOSE_TIMEOUT)
    print("stopped", flush=True)
    if closer.is_alive():  # a link that is gone holds the close: do not wait for it
        print(f"swarm router: links still closing after {CLOSE_TIMEOUT:g} s", file=sys.stderr)
    sys.stderr.flush()
    # Out now, closed or not: the interpreter's exit would wait on Zenoh's runtime threads
    # (a router stopped under load once ended with a non-zero status, nothing said).
    os._exit(0)


def _stop_signals() -> int:
    """A pipe's read end that becomes readable once SIGINT or SIGTERM has come. The kernel
    hands a process's signal to any of its threads, Zenoh's included, and a signal taken by
    another thread never woke a main thread waiting on a lock; Python's C handler, whichever
    thread runs it, writes the signal's number to the wakeup pipe, which the main thread
    reads."""
    reader, writer = os.pipe()
    os.set_blocking(writer, False)
    signal.set_wakeup_fd(writer, warn_on_full_buffer=False)
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: None)
    return reader


def _close(session: zenoh.Session) -> None:
    closing: Any = session  # the zenoh stubs leave close() untyped
    try:
        closing.close()
    except zenoh.ZError as exc:  # a client whose link is gone cannot acknowledge it
        print(f"swarm router: closing: {exc}", file=sys.stderr)
