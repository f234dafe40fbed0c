"""Test support: run the emulator in a background thread (its own event loop)."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sim_vehicle.emulator import Emulator, EmulatorConfig


@contextmanager
def running(config: EmulatorConfig) -> Iterator[Emulator]:
    """The emulator, started and serving in a thread until the block ends."""
    started = threading.Event()
    box: dict[str, Any] = {}

    async def main() -> None:
        emulator = Emulator(config)
        box.update(emulator=emulator, loop=asyncio.get_running_loop(), stop=asyncio.Event())
        try:
            await emulator.start()
        finally:
            started.set()
        try:
            await emulator.serve(box["stop"])
        finally:
            await emulator.close()

    def thread_main() -> None:
        try:
            asyncio.run(main())
        except BaseException as exc:
            box["error"] = exc
            started.set()

    thread = threading.Thread(target=thread_main, name="emulator", daemon=True)
    thread.start()
    assert started.wait(10), "emulator did not start"
    if "error" in box:
        raise box["error"]
    try:
        yield box["emulator"]
    finally:
        box["loop"].call_soon_threadsafe(box["stop"].set)
        thread.join(10)
        assert not thread.is_alive(), "emulator did not stop"
    if "error" in box:
        raise box["error"]
