"""The fleet's keys folder (`swarm keys init`), the bus security made from it, and how the
commands' --keys hand each vehicle its own signing key and bus identity."""

from __future__ import annotations

import argparse
import json
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from gcs.cli import build_parser, main
from gcs.keys_command import ROUTER_CONFIG
from gcs.up import UpOptions, child_commands
from vehicle_link.agent import AgentConfig
from vehicle_link.agent_command import agents_of
from vehicle_link.bus import keys as bus_keys
from vehicle_link.bus.options import add_bus_arguments, bus_config_of
from vehicle_link.bus.tls import access_control, bus_security
from vehicle_link.bus.zenoh_io import BusConfig, ZenohConfigError
from vehicle_link.fleet_secrets import (
    MANIFEST,
    fleet_keys,
    identity_names,
    init_keys,
    read_manifest,
)
from vehicle_link.mission.loader import load_scenario
from vehicle_link.signing import read_key_file

pytestmark = pytest.mark.timeout(60)
MISSION = "keys-test"


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _secrets(folder: Path) -> list[str]:
    """Every private key's text: the signing keys' hex and the PEM keys' base64 lines."""
    found: list[str] = []
    for path in [*folder.glob("mavlink/*.key"), *folder.glob("tls/*.key")]:
        found += [line for line in path.read_text().splitlines() if not line.startswith("---")]
    return found


def test_init_makes_signing_keys_a_ca_and_certificates(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    manifest = init_keys(folder, MISSION, [1, 2, 3])
    assert _mode(folder) == 0o700
    assert manifest.vehicles == (1, 2, 3) and manifest.signing == "per-vehicle"
    signing = [read_key_file(manifest.signing_keys[v]) for v in (1, 2, 3)]
    assert all(len(k) == 32 for k in signing) and len(set(signing)) == 3
    ca = x509.load_pem_x509_certificate(manifest.ca_certificate.read_bytes())
    assert set(manifest.certificates) == {"gcs", "router", "vehicle-1", "vehicle-2", "vehicle-3"}
    for name, (cert_path, key_path) in manifest.certificates.items():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        cert.verify_directly_issued_by(ca)
        cn = cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value
        assert cn == name
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        assert isinstance(cert.public_key(), ec.EllipticCurvePublicKey)
        assert _mode(key_path) == 0o600
    for path in [*folder.glob("mavlink/*"), folder / "tls" / "ca.key"]:
        assert _mode(path) == 0o600
    text = (folder / MANIFEST).read_text()
    assert not [s for s in _secrets(folder) if s in text]  # names and paths only
    assert read_manifest(folder) == manifest


def test_fleet_key_and_extra_hosts(tmp_path: Path) -> None:
    manifest = init_keys(tmp_path / "k", MISSION, [1, 2], "fleet", hosts=["10.0.0.5", "gs.lan"])
    assert manifest.signing_keys[1] == manifest.signing_keys[2] == tmp_path / "k/mavlink/fleet.key"
    assert [p.name for p in (tmp_path / "k/mavlink").iterdir()] == ["fleet.key"]
    cert = x509.load_pem_x509_certificate(manifest.certificates["router"][0].read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["localhost", "gs.lan"]
    assert len(san.get_values_for_type(x509.IPAddress)) == 2


def test_init_refuses_an_existing_folder(tmp_path: Path) -> None:
    (tmp_path / "keys").mkdir()
    with pytest.raises(ValueError, match=r"keys: already exists; refusing to overwrite it"):
        init_keys(tmp_path / "keys", MISSION, [1])
    assert not list((tmp_path / "keys").iterdir())


def test_access_control_rules() -> None:
    acl = access_control(MISSION, [1, 2])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    policies = {p["id"]: (p["rules"], p["subjects"]) for p in acl["policies"]}
    assert subjects["fleet"] == identity_names([1, 2])
    assert subjects["hubs"] == ["gcs", "router"]
    assert subjects["vehicle-2"] == ["vehicle-2"]
    root = f"swarm/{MISSION}/**"
    assert rules["relay"]["key_exprs"] == [root] and rules["relay"]["flows"] == ["ingress"]
    assert policies["hubs"] == (["relay"], ["hubs"])  # only hubs put the command
    assert rules["vehicle-2"]["key_exprs"] == [
        f"swarm/{MISSION}/vehicle/2/**",
        bus_keys.vehicle_presence(MISSION, 2),
    ]
    assert rules["vehicle-2"]["messages"] == ["put", "liveliness_token"]
    assert policies["vehicle-2"] == (["vehicle-2"], ["vehicle-2"])
    assert all(r["permission"] == "allow" for r in acl["rules"])
    ingress_puts = [r for r in acl["rules"] if "put" in r["messages"] and "ingress" in r["flows"]]
    assert {r["id"] for r in ingress_puts} == {"relay", "vehicle-1", "vehicle-2"}


def _bus_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(list(argv))


def test_bus_options_with_keys(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    init_keys(folder, MISSION, [1])
    with_keys = ("--zenoh-keys", str(folder), "--zenoh-identity")
    config = bus_config_of(
        _bus_args("--zenoh-connect", "tls/127.0.0.1:7447", *with_keys, "vehicle-1")
    )
    assert config.security == bus_security(folder, "vehicle-1")
    assert config.security is not None and config.security.certificate.name == "vehicle-1.pem"
    with pytest.raises(ValueError, match=r"endpoint: with keys, expected tls/HOST:PORT"):
        bus_config_of(_bus_args("--zenoh-connect", "tcp/127.0.0.1:7447", *with_keys, "gcs"))
    with pytest.raises(ValueError, match=r"^zenoh-keys: .*no identity 'vehicle-9'"):
        bus_config_of(_bus_args(*with_keys, "vehicle-9"))
    with pytest.raises(ValueError, match="go together"):
        bus_config_of(_bus_args("--zenoh-keys", str(folder)))
    with pytest.raises(ValueError, match=r"^zenoh-keys: .*manifest.json: cannot read it"):
        bus_config_of(_bus_args("--zenoh-keys", str(tmp_path), "--zenoh-identity", "gcs"))


def test_group_readable_private_key_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    init_keys(folder, MISSION, [1])
    key = folder / "tls" / "gcs.key"
    key.chmod(0o640)
    with pytest.raises(ValueError) as refused:
        bus_security(folder, "gcs")
    message = str(refused.value)
    assert message == f"{key} may be accessed by group or others (mode 0640); chmod 600 it"
    assert not [s for s in _secrets(folder) if s in message]
    bus_security(folder, "vehicle-1")  # the other identities still load


def test_cli_prints_no_key_material(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "keys"
    assert main(["keys", "init", str(folder), "--mission", "paper-1", "--fleet-key"]) == 0
    out, err = capsys.readouterr()
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["mission"] == "paper-1" and manifest["signing"]["mode"] == "fleet"
    assert manifest["vehicles"] == [1, 2, 3, 4]
    assert "tls/vehicle-4.key" in out
    assert not [s for s in _secrets(folder) if s in out + err]
    router = (folder / ROUTER_CONFIG).read_text()
    assert json.loads(router)["access_control"]["default_permission"] == "deny"
    assert not [s for s in _secrets(folder) if s in router]  # paths only
    assert main(["keys", "init", str(folder), "--mission", "paper-1"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"swarm: error: {folder}: already exists; refusing to overwrite it"
    ]


def test_fleet_keys_check_the_mission_the_vehicles_and_the_modes(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    manifest = init_keys(folder, MISSION, [1, 2])
    signing = fleet_keys(folder, MISSION, [1, 2])
    assert signing == {v: read_key_file(manifest.signing_keys[v]) for v in (1, 2)}
    assert signing[1] != signing[2] and all(len(k) == 32 for k in signing.values())
    with pytest.raises(ValueError, match=rf"^keys: .*manifest.json: keys of mission '{MISSION}'"):
        fleet_keys(folder, "other", [1])
    with pytest.raises(ValueError, match=r"^keys: .*manifest.json: no signing key for vehicle 3$"):
        fleet_keys(folder, MISSION, [1, 3])
    exposed = manifest.signing_keys[2]
    exposed.chmod(0o640)
    with pytest.raises(ValueError) as refused:
        fleet_keys(folder, MISSION, [1, 2])
    assert str(refused.value) == (
        f"keys: {exposed} may be accessed by group or others (mode 0640); chmod 600 it"
    )
    assert not [s for s in _secrets(folder) if s in str(refused.value)]
    fleet = init_keys(tmp_path / "fleet", MISSION, [1, 2], "fleet")
    assert len(set(fleet_keys(fleet.folder, MISSION, [1, 2]).values())) == 1


def test_zenoh_config_files_naming_exposed_private_keys_are_refused(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    assert main(["keys", "init", str(folder), "--mission", "paper-1"]) == 0
    router = folder / ROUTER_CONFIG
    BusConfig(config_file=router)  # its own key is owner-only
    exposed = tmp_path / "client.key"
    exposed.write_bytes((folder / "tls" / "gcs.key").read_bytes())
    exposed.chmod(0o604)
    client = tmp_path / "client.json5"
    client.write_text(json.dumps({"transport": {"link": {"tls": {
        "connect_private_key": str(exposed)}}}}))  # fmt: skip
    with pytest.raises(ZenohConfigError) as refused:
        BusConfig(config_file=client)
    assert str(refused.value) == (
        f"zenoh-config: {exposed} may be accessed by group or others (mode 0604); chmod 600 it"
    )
    with pytest.raises(ZenohConfigError, match=r"^zenoh-config: .*nope.json5: "):
        BusConfig(config_file=tmp_path / "nope.json5")


def _agents(*argv: str) -> list[tuple[AgentConfig, BusConfig]]:
    args = build_parser().parse_args(["agent", "--all", "--mission", "paper-1", *argv])
    return agents_of(args, load_scenario("paper-1"))


def test_agents_with_keys_sign_and_join_the_bus_each_as_its_vehicle(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    manifest = init_keys(folder, "paper-1", [1, 2, 3, 4])
    agents = _agents("--keys", str(folder), "--zenoh-connect", "tls/127.0.0.1:7447")
    assert [config.vehicle_id for config, _ in agents] == [1, 2, 3, 4]
    for config, bus in agents:
        vid = config.vehicle_id
        assert config.link.signing_key == manifest.signing_key(vid)
        assert bus.security == bus_security(folder, f"vehicle-{vid}")
    assert len(set(bus for _, bus in agents)) == 4  # one session each
    plain = _agents("--zenoh-connect", "tcp/127.0.0.1:7447")
    assert len(set(bus for _, bus in plain)) == 1  # one session for all
    assert all(config.link.signing_key is None for config, _ in plain)
    with pytest.raises(ValueError, match=r"^keys: endpoint: with keys, expected tls/HOST:PORT"):
        _agents("--keys", str(folder), "--zenoh-connect", "tcp/127.0.0.1:7447")
    with pytest.raises(ValueError, match=r"^keys: gives the bus identity"):
        _agents("--keys", str(folder), "--zenoh-keys", str(folder), "--zenoh-identity", "gcs")


def test_up_with_keys_hands_them_to_every_child(tmp_path: Path) -> None:
    folder = tmp_path / "keys"
    init_keys(folder, "paper-1", [1, 2, 3, 4])
    options = UpOptions("paper-1", keys=folder)
    scenario = load_scenario("paper-1")
    commands = child_commands(scenario, tmp_path, options, 5760, "tls/127.0.0.1:7447")
    keys = ["--keys", str(folder.resolve())]
    assert " ".join(keys) in " ".join(commands["agents"])
    assert " ".join(keys) in " ".join(commands["emulator"])
    assert "--zenoh-keys" in commands["gcs"] and "--keys" not in commands["gcs"]
    gcs = build_parser().parse_args(commands["gcs"])
    assert bus_config_of(gcs).security == bus_security(folder.resolve(), "gcs")
    with pytest.raises(ValueError, match=r"^keys: .*keys of mission 'paper-1', not 'paper-2'"):
        UpOptions("paper-2", keys=folder)
    (folder / "tls" / "gcs.key").chmod(0o644)
    with pytest.raises(ValueError, match=r"^keys: .*gcs.key may be accessed by group or others"):
        UpOptions("paper-1", keys=folder)
