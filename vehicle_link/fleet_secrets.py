"""The fleet's secrets: MAVLink 2 signing keys and the certificate authority of the bus.

A keys folder, as `swarm keys init` lays it out:

    manifest.json                what is where (names and paths only, never key material)
    mavlink/vehicle-<id>.key     one signing key per vehicle link (or mavlink/fleet.key):
                                 32 random bytes as 64 hex digits, the `read_key_file` format
    tls/ca.pem, tls/ca.key       the fleet CA (ECDSA P-256, self-signed)
    tls/<name>.pem, <name>.key   certificate and key of each bus identity: "gcs", "router",
                                 "vehicle-<id>" (the name is the certificate's common name)

The folder is 0700 and every private key 0600. Certificates carry 127.0.0.1 and localhost
among their names (so loopback endpoints verify) plus any hosts asked for.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
import stat
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from vehicle_link.signing import read_key

MANIFEST = "manifest.json"
FORMAT = 1
GCS, ROUTER = "gcs", "router"
SIGNING_MODES = ("per-vehicle", "fleet")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost")
#: Days a certificate is valid (a field season; make new keys after it).
VALID_DAYS = 365


def vehicle_identity(vehicle_id: int) -> str:
    """The bus identity (certificate common name) of a vehicle's agent."""
    return f"vehicle-{vehicle_id}"


def identity_names(vehicle_ids: Sequence[int]) -> list[str]:
    return [GCS, ROUTER, *(vehicle_identity(v) for v in vehicle_ids)]


@dataclass(frozen=True)
class Manifest:
    """What a keys folder holds; paths are absolute (resolved against the folder)."""

    folder: Path
    mission: str
    vehicles: tuple[int, ...]
    signing: str
    signing_keys: dict[int, Path]
    ca_certificate: Path
    certificates: dict[str, tuple[Path, Path]]  # identity -> (certificate, private key)

    def identity(self, name: str) -> tuple[Path, Path]:
        """(certificate, private key) of an identity; ValueError naming the known ones."""
        if name not in self.certificates:
            known = ", ".join(self.certificates)
            raise ValueError(f"{self.folder / MANIFEST}: no identity {name!r} (one of {known})")
        return self.certificates[name]

    def signing_key(self, vehicle_id: int) -> bytes:
        """The 32-byte MAVLink signing key of a vehicle's link (its own or the fleet key);
        ValueError, one line naming the file (never the key), if it is missing or group or
        others may access it."""
        if vehicle_id not in self.signing_keys:
            raise ValueError(f"{self.folder / MANIFEST}: no signing key for vehicle {vehicle_id}")
        path = check_private(self.signing_keys[vehicle_id])
        try:
            return read_key(path.read_bytes())
        except OSError as exc:
            raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _san(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _usage(ca: bool) -> x509.KeyUsage:
    """A CA signs certificates; an end entity signs its TLS handshakes."""
    return x509.KeyUsage(
        digital_signature=not ca, content_commitment=False, key_encipherment=False,
        data_encipherment=False, key_agreement=False, key_cert_sign=ca, crl_sign=ca,
        encipher_only=False, decipher_only=False,
    )  # fmt: skip


def make_ca(
    now: datetime.datetime, days: int = VALID_DAYS
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA that may sign end-entity certificates only (path length 0)."""
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name("swarm fleet CA"))
        .issuer_name(_name("swarm fleet CA"))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(ca=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def issue(
    ca_key: ec.EllipticCurvePrivateKey,
    ca_cert: x509.Certificate,
    common_name: str,
    hosts: Sequence[str],
    now: datetime.datetime,
    days: int = VALID_DAYS,
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A key and a certificate for `common_name`, usable both to listen (server) and to
    connect (client), valid for `hosts` (IP addresses or DNS names)."""
    key = ec.generate_private_key(ec.SECP256R1())
    names = [_san(h) for h in dict.fromkeys([*LOOPBACK_HOSTS, *hosts])]
    eku = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    ca_ski = ca_cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(ca=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(eku), critical=False)
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def _write(path: Path, data: bytes, mode: int) -> None:
    """Create path with mode (never replacing a file)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as file:
        file.write(data)


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _pem_cert(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def init_keys(
    folder: Path,
    mission: str,
    vehicle_ids: Sequence[int],
    signing: str = "per-vehicle",
    hosts: Sequence[str] = (),
) -> Manifest:
    """Create `folder` (it must not exist) with the fleet's keys; returns its manifest."""
    if signing not in SIGNING_MODES:
        raise ValueError(f"signing: one of {', '.join(SIGNING_MODES)}, got {signing!r}")
    try:
        folder.mkdir(mode=0o700, parents=True)
    except FileExistsError:
        raise ValueError(f"{folder}: already exists; refusing to overwrite it") from None
    (folder / "mavlink").mkdir(mode=0o700)
    (folder / "tls").mkdir(mode=0o700)

    names = ["fleet"] if signing == "fleet" else [vehicle_identity(v) for v in vehicle_ids]
    for name in names:
        secret = secrets.token_bytes(32).hex().encode() + b"\n"
        _write(folder / "mavlink" / f"{name}.key", secret, 0o600)
    signing_files = {
        str(v): f"mavlink/{names[0] if signing == 'fleet' else vehicle_identity(v)}.key"
        for v in vehicle_ids
    }

    now = datetime.datetime.now(datetime.UTC)
    ca_key, ca_cert = make_ca(now)
    _write(folder / "tls" / "ca.pem", _pem_cert(ca_cert), 0o644)
    _write(folder / "tls" / "ca.key", _pem_key(ca_key), 0o600)
    identities: dict[str, dict[str, str]] = {}
    for name in identity_names(vehicle_ids):
        key, cert = issue(ca_key, ca_cert, name, hosts, now)
        _write(folder / "tls" / f"{name}.pem", _pem_cert(cert), 0o644)
        _write(folder / "tls" / f"{name}.key", _pem_key(key), 0o600)
        identities[name] = {"certificate": f"tls/{name}.pem", "private_key": f"tls/{name}.key"}

    manifest = {
        "format": FORMAT,
        "mission": mission,
        "vehicles": list(vehicle_ids),
        "signing": {"mode": signing, "keys": signing_files},
        "tls": {
            "ca_certificate": "tls/ca.pem",
            "ca_private_key": "tls/ca.key",
            "hosts": list(dict.fromkeys([*LOOPBACK_HOSTS, *hosts])),
            "identities": identities,
        },
    }
    _write(folder / MANIFEST, (json.dumps(manifest, indent=2) + "\n").encode(), 0o644)
    return read_manifest(folder)


def read_manifest(folder: Path) -> Manifest:
    """The manifest of a keys folder; ValueError (one line naming the file) if unreadable."""
    path = folder / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("format") != FORMAT:
            raise ValueError(f"format {data.get('format')!r}, expected {FORMAT}")
        tls = data["tls"]
        return Manifest(
            folder=folder,
            mission=str(data["mission"]),
            vehicles=tuple(int(v) for v in data["vehicles"]),
            signing=str(data["signing"]["mode"]),
            signing_keys={int(v): folder / p for v, p in data["signing"]["keys"].items()},
            ca_certificate=folder / tls["ca_certificate"],
            certificates={
                name: (folder / files["certificate"], folder / files["private_key"])
                for name, files in tls["identities"].items()
            },
        )
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"{path}: not a keys manifest ({exc})") from None


def fleet_keys(folder: Path, mission: str, vehicle_ids: Iterable[int]) -> dict[int, bytes]:
    """Each listed vehicle's signing key from a keys folder made for `mission`; ValueError
    "keys: ..." (one line naming the file, never a key) otherwise."""
    try:
        manifest = read_manifest(folder)
        if manifest.mission != mission:
            raise ValueError(
                f"{folder / MANIFEST}: keys of mission {manifest.mission!r}, not {mission!r}"
            )
        return {vid: manifest.signing_key(vid) for vid in vehicle_ids}
    except ValueError as exc:
        raise ValueError(f"keys: {exc}") from None


def check_private(path: Path) -> Path:
    """path, if it is a file that only its owner may access (like ssh); else ValueError,
    one line naming the file and the reason."""
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    if os.name == "posix" and mode & 0o077:
        raise ValueError(
            f"{path} may be accessed by group or others (mode {mode:04o}); chmod 600 it"
        )
    return path
