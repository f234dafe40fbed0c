"""The process clock (vehicle_link.clock): a sped-up clock runs K times the wall clock from
its epoch, processes given the same K and epoch agree, and its waits last 1/K as long."""

from __future__ import annotations

import argparse
import asyncio
import time

import pytest

from vehicle_link.clock import Clock, add_clock_arguments, clock, clock_of, use_clock


def test_a_sped_up_clock_reads_k_times_the_wall_time_since_its_epoch() -> None:
    epoch = time.time() - 100.0
    before = time.time()
    now = Clock(3.0, epoch).now()
    after = time.time()
    assert epoch + 3.0 * (before - epoch) <= now <= epoch + 3.0 * (after - epoch)


def test_two_processes_with_the_same_speedup_and_epoch_agree() -> None:
    epoch = time.time()
    a, b = Clock(4.0, epoch), Clock(4.0, epoch)
    first = a.now()
    second = b.now()
    third = a.now()
    assert first <= second <= third  # one time line, whichever object reads it


def test_the_real_time_clock_is_the_wall_clock() -> None:
    before, now, after = time.time(), Clock().now(), time.time()
    assert before <= now <= after


def test_waits_are_in_the_clocks_seconds() -> None:
    fast = Clock(50.0, time.time())
    assert fast.wall(10.0) == pytest.approx(0.2)

    async def waits() -> None:
        never = asyncio.Event()
        with pytest.raises(TimeoutError):
            await fast.wait_for(never.wait(), 5.0)  # 0.1 s of wall time
        with pytest.raises(TimeoutError):
            async with fast.timeout(5.0):
                await never.wait()
        await fast.sleep(5.0)

    asyncio.run(waits())


@pytest.mark.parametrize(
    ("speedup", "epoch", "says"),
    [(0.0, 0.0, "speedup"), (float("inf"), 0.0, "speedup"), (2.0, -1.0, "clock-epoch")],
)
def test_a_bad_clock_is_refused_naming_its_option(speedup: float, epoch: float, says: str) -> None:
    with pytest.raises(ValueError, match=f"^{says}: "):
        Clock(speedup, epoch)


def test_the_options_give_the_process_its_clock() -> None:
    parser = argparse.ArgumentParser()
    add_clock_arguments(parser)
    assert clock_of(parser.parse_args([])) == Clock()
    given = clock_of(parser.parse_args(["--speedup", "2", "--clock-epoch", "1000"]))
    assert given == Clock(2.0, 1000.0)
    default_epoch = clock_of(parser.parse_args(["--speedup", "2"]))
    assert abs(default_epoch.epoch - time.time()) < 60.0  # this process's start
    try:
        use_clock(given)
        assert clock() is given
    finally:
        use_clock(Clock())
