"""The errors a command reports as one line, `swarm: error: ...`, exit status 2: input it
cannot use (a mission file, an option, an endpoint). str() is the whole report, naming the
file, key or option and the reason."""

from __future__ import annotations


class UsageError(Exception):
    """Input a command cannot use; str() is the one-line report."""
