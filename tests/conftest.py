"""How the suite is spread over `make test`'s two workers (pytest-xdist, `--dist loadgroup`).

Tests that share something carry an `xdist_group` mark, so that one worker runs them: the
SITL tier's session flights and every test that starts PX4 SITL, whose instance numbers
are machine-wide (`SITL_GROUP`, tests/sitl/support.py), and the packaging tests' wheels and
environments. Every other test goes on its own to whichever worker is free. Longest first,
so that the short tests fill the end: the groups (each one unit of work, the SITL one
about 18 minutes), then the other slow tests, then the rest, in collection order within
each.
"""

from __future__ import annotations

import pytest


def _rank(item: pytest.Item) -> tuple[bool, bool]:
    return (
        item.get_closest_marker("xdist_group") is None,
        item.get_closest_marker("slow") is None,
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=_rank)
