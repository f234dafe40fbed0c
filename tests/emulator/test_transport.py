"""The emulator's TCP endpoint closes cleanly whatever its clients are doing."""

from __future__ import annotations

import asyncio
from typing import Any

from sim_vehicle.codec import Counters
from sim_vehicle.transport import Link, TcpEndpoint


def _ignore(link: Link, msgs: list[Any]) -> None:
    pass


async def _close_while_a_client_closes() -> list[dict[str, Any]]:
    errors: list[dict[str, Any]] = []
    asyncio.get_running_loop().set_exception_handler(lambda loop, context: errors.append(context))
    endpoint = TcpEndpoint(_ignore, Counters(), None)
    await endpoint.open("127.0.0.1", 0)
    _, writer = await asyncio.open_connection(*endpoint.address)
    async with asyncio.timeout(10.0):
        while not endpoint._clients:  # the server accepts on a later loop iteration
            await asyncio.sleep(0.01)
        (client,) = endpoint._clients
        client.cancel()  # its read ends; it is now closing its writer
        while endpoint.links:
            await asyncio.sleep(0)
        await endpoint.close()  # cancels it again, inside the writer's close
    writer.close()
    await writer.wait_closed()
    await asyncio.sleep(0)  # the server's done-callback of the client runs on the next turn
    return errors


def test_closing_during_a_clients_own_close_logs_no_error() -> None:
    """A client task that ends cancelled makes Python 3.11's server callback raise (logged
    as 'Exception in callback'): the endpoint's client never ends cancelled."""
    assert asyncio.run(_close_while_a_client_closes()) == []
