"""The errors a command reports as one line, `swarm: error: ...`, exit status 2: input it
cannot use, by kind (a file, an option, an endpoint). str() is the whole report, naming the
file, option or endpoint first, then the reason."""

from __future__ import annotations


class UsageError(Exception):
    """Input a command cannot use; str() is the one-line report."""


class FileError(UsageError):
    """A file or folder a command was given that it cannot read, write or use: a mission
    file, a keys folder, a flight folder, the autopilot builds an environment variable
    points at. str() starts with the path (a built-in scenario: its name; an environment
    variable: its name), then, for a mission file, the dotted key, then the reason."""


class OptionError(UsageError):
    """A command-line option (or argument) whose value cannot be used, alone or with the
    others. str() starts with the option as typed (`--count`, `--first/--count`), then the
    reason."""

    @classmethod
    def of(cls, error: Exception) -> OptionError:
        """The report of an error whose message is "option: reason" (the ValueError of a
        configuration built from the options): "--option: reason"."""
        return cls(f"--{error}")


class EndpointError(UsageError):
    """A network endpoint that cannot be opened or reached (busy, invalid, nobody answering).
    str() names the option and its endpoints (the bus, with no endpoint given), then the
    reason."""
