"""Security of the swarm bus: Zenoh TLS with mutual authentication and access control.

With keys (see `vehicle_link.fleet_secrets`) every session runs over `tls/HOST:PORT` endpoints,
presents its own certificate, and accepts only peers whose certificate the fleet CA signed
(mutual TLS); the certificate's common name is the peer's identity. Every session then
applies the same access control on its links, default deny:

* every fleet identity may subscribe (and watch liveliness) on `swarm/<mission>/**`, and is
  sent what it subscribed to;
* the ground station and the router may put anything of the mission: they are the hubs that
  relay everyone's messages, and only they may put the formation command, the target
  estimate and operator actions;
* the agent `vehicle-<id>` may put only `swarm/<mission>/vehicle/<id>/**` and declare only
  its own presence token.

A peer without a fleet certificate cannot open a session; one that reached a session
otherwise (a cleartext link) matches no subject and gets nothing through.

A Zenoh configuration file given instead (`--zenoh-config`, e.g. the router's) names its
private keys itself: `check_private_keys` holds them to the same 0600 rule (`BusConfig`
checks every file it reads).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from vehicle_link import fleet_secrets as fleet_keys
from vehicle_link.bus import keys

#: What a subscriber sends: its subscription, its liveliness subscription and query.
_SUBSCRIBE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
#: What a publisher sends: samples and liveliness tokens.
_PUBLISH = ["put", "liveliness_token"]
_TLS = "transport/link/tls"
#: The settings of a Zenoh configuration that name a TLS private key file.
PRIVATE_KEY_SETTINGS = (f"{_TLS}/listen_private_key", f"{_TLS}/connect_private_key")


@dataclass(frozen=True)
class BusSecurity:
    """A session's TLS identity (PEM files) and the access control it enforces (the
    `access_control` section of a Zenoh configuration)."""

    root_ca: Path
    certificate: Path
    private_key: Path
    access_control: dict[str, Any] = field(hash=False)

    def zenoh_settings(self) -> dict[str, Any]:
        """Zenoh configuration path -> value: the same certificate to listen and to connect,
        mutual TLS, host names verified on connect (the certificates list 127.0.0.1 and
        localhost, and the hosts given to `swarm keys init`)."""
        return {
            f"{_TLS}/root_ca_certificate": str(self.root_ca),
            f"{_TLS}/listen_certificate": str(self.certificate),
            f"{_TLS}/listen_private_key": str(self.private_key),
            f"{_TLS}/connect_certificate": str(self.certificate),
            f"{_TLS}/connect_private_key": str(self.private_key),
            f"{_TLS}/enable_mtls": True,
            f"{_TLS}/verify_name_on_connect": True,
            "access_control": self.access_control,
        }


def zenoh_document(security: BusSecurity) -> dict[str, Any]:
    """The settings as a Zenoh configuration file's nested object (for `swarm router
    --zenoh-config`, which takes no keys option)."""
    document: dict[str, Any] = {}
    for path, value in security.zenoh_settings().items():
        *parents, leaf = path.split("/")
        node = document
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
    return document


def _rule(rule_id: str, messages: list[str], flows: list[str], exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "messages": messages,
        "flows": flows,
        "key_exprs": exprs,
    }


def access_control(mission: str, vehicle_ids: Sequence[int]) -> dict[str, Any]:
    """The Zenoh `access_control` configuration of a mission's fleet (see the module)."""
    root = f"{keys.ROOT}/{keys.check_mission(mission)}/**"
    hubs = [fleet_keys.GCS, fleet_keys.ROUTER]
    everyone = fleet_keys.identity_names(vehicle_ids)
    rules = [
        _rule("subscribe", _SUBSCRIBE, ["ingress", "egress"], [root]),
        _rule("deliver", _PUBLISH, ["egress"], [root]),
        _rule("relay", _PUBLISH, ["ingress"], [root]),
    ]
    subjects: list[dict[str, Any]] = [
        {"id": "fleet", "cert_common_names": everyone},
        {"id": "hubs", "cert_common_names": hubs},
    ]
    policies = [
        {"id": "fleet", "rules": ["subscribe", "deliver"], "subjects": ["fleet"]},
        {"id": "hubs", "rules": ["relay"], "subjects": ["hubs"]},
    ]
    for vid in vehicle_ids:
        name = fleet_keys.vehicle_identity(vid)
        own = [f"{keys.ROOT}/{mission}/vehicle/{vid}/**", keys.vehicle_presence(mission, vid)]
        rules.append(_rule(name, _PUBLISH, ["ingress"], own))
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": [name], "subjects": [name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def bus_security(folder: Path, identity: str) -> BusSecurity:
    """The security settings of `identity` from a keys folder; ValueError (one line naming
    the file) if the folder lacks a file or the identity's private key is not 0600."""
    manifest = fleet_keys.read_manifest(folder)
    certificate, private_key = manifest.identity(identity)
    for path in (manifest.ca_certificate, certificate):
        if not path.is_file():
            raise ValueError(f"{path}: no such file")
    return BusSecurity(
        root_ca=manifest.ca_certificate,
        certificate=certificate,
        private_key=fleet_keys.check_private(private_key),
        access_control=access_control(manifest.mission, manifest.vehicles),
    )


def check_private_keys(config: zenoh.Config) -> None:
    """ValueError (naming the file, never its content) unless every TLS private key that a
    Zenoh configuration names may be accessed by its owner only."""
    for setting in PRIVATE_KEY_SETTINGS:
        path = json.loads(config.get_json(setting))
        if path is not None:
            fleet_keys.check_private(Path(path))
