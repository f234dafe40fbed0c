"""Signing-key files: one reader for the agent and the emulator, which refuses a file that
group or others may read (as ssh does) and never shows the key."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from gcs.cli import main
from vehicle_link.mavlink_io import LinkConfig
from vehicle_link.signing import read_key_file

PASSPHRASE = b"correct horse battery staple"
KEY = hashlib.sha256(PASSPHRASE).digest()


def _key_file(tmp_path: Path, mode: int) -> Path:
    path = tmp_path / "swarm.key"
    path.write_bytes(PASSPHRASE + b"\n")
    path.chmod(mode)
    return path


def _assert_secret_absent(text: str) -> None:
    for secret in (PASSPHRASE.decode(), KEY.hex(), repr(KEY)):
        assert secret not in text


@pytest.mark.parametrize("mode", [0o600, 0o400])
def test_a_key_only_its_owner_can_read_is_accepted(tmp_path: Path, mode: int) -> None:
    assert read_key_file(_key_file(tmp_path, mode)) == KEY


@pytest.mark.parametrize(
    ("mode", "reason"),
    [
        (0o644, "is readable by others (mode 0644)"),
        (0o604, "is readable by others (mode 0604)"),
        (0o640, "is readable by group (mode 0640)"),
        (0o620, "is accessible by group or others (mode 0620)"),
    ],
)
def test_a_key_open_to_group_or_others_is_refused(tmp_path: Path, mode: int, reason: str) -> None:
    path = _key_file(tmp_path, mode)
    with pytest.raises(ValueError) as error:
        read_key_file(path, "--signing-key")
    assert str(error.value) == f"--signing-key: {path} {reason}; chmod 600 it"
    _assert_secret_absent(str(error.value))


def test_a_missing_key_file_is_one_line_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^--signing-key: cannot read .*nope\.key: No such file"):
        read_key_file(tmp_path / "nope.key")


@pytest.mark.parametrize(
    "argv",
    [
        ["agent", "--mission", "paper-1", "--mavlink", "tcp:127.0.0.1:9"],
        ["agent", "--all", "--scenario", "paper-1"],
        ["emulate", "--count", "1"],
    ],
)
def test_both_commands_refuse_an_exposed_key_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    path = _key_file(tmp_path, 0o644)
    assert main([*argv, "--signing-key", str(path)]) == 2
    out = capsys.readouterr()
    assert out.err == (
        f"swarm: error: --signing-key: {path} is readable by others (mode 0644); chmod 600 it\n"
    )
    _assert_secret_absent(out.out + out.err)


def test_the_key_is_not_in_the_link_configuration_repr() -> None:
    config = LinkConfig("tcp:127.0.0.1:5760", signing_key=KEY)
    _assert_secret_absent(repr(config))
