"""How the suite is spread over `make test`'s two workers (pytest-xdist, `--dist loadgroup`).

Tests that share something costly carry an `xdist_group` mark, so that one worker makes it
once: the SITL tier's session flights (`sitl_flight`, tests/sitl/conftest.py) and the
packaging tests' wheels and environments. Every other test goes on its own to whichever
worker is free. Longest first, so that the short tests fill the end: the groups (each one
unit of work, the SITL flights' about 14 minutes), then the other slow tests, then the rest,
in collection order within each.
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
