"""A robot's certificate authority and its node certificates (``naza certs init|issue|show``).

One directory per robot holds::

    ca.crt              the robot's CA certificate (copied to every machine)
    ca.key              the CA's private key (0600; stays on the machine that issues certificates)
    <name>.crt          a node's certificate, signed by the CA
    <name>.key          its private key (0600; copied only to the machine that runs that node)

A certificate's common name is its node name, and the name says the role, because Zenoh's
access control matches peers by common name (:mod:`comms.security` builds the rules from it):

=========  ==========================================  =====================================
role       name (common name)                          may publish
=========  ==========================================  =====================================
host       ``host``                                    leg targets and references, host/cmd
plant      ``plant``                                   plant state, leg sensors
leg        ``leg<i>`` or ``legs<a>-<b>`` (legs a..b)   leg/<i>/cmd and leg/<i>/status of its legs
monitor    any other name (``ops``, ``laptop-1``...)   nothing: reads status and health only
=========  ==========================================  =====================================

Keys are EC P-256, written with mode 0600 into a directory of mode 0700, and never printed:
the commands print paths and fingerprints only. Every certificate carries the subject
alternative names a peer checks when it connects (``127.0.0.1`` and ``localhost`` always, plus
``--host`` names and addresses), and both the server and the client extended key usage, since a
Zenoh peer both listens and connects.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from comms.keys import validate_name

ROLES: tuple[str, ...] = ("host", "leg", "plant", "monitor")
"""Node roles a certificate can be issued for."""

CA_CERT = "ca.crt"
"""File name of the CA certificate in a certificate directory."""
CA_KEY = "ca.key"
"""File name of the CA private key."""

KEY_MODE = 0o600
"""File mode of every private key (owner read/write only)."""
DIR_MODE = 0o700
"""File mode of a certificate directory a command creates."""

DEFAULT_CA_DAYS = 3650
"""Validity of a CA certificate (days)."""
DEFAULT_NODE_DAYS = 365
"""Validity of a node certificate (days)."""

LOOPBACK_SANS: tuple[str, ...] = ("127.0.0.1", "localhost")
"""Subject alternative names every node certificate carries."""

_LEG_ONE = re.compile(r"^leg(\d+)$")
_LEG_RANGE = re.compile(r"^legs(\d+)-(\d+)$")
_RESERVED = re.compile(r"^(host|plant|legs?\d.*)$")


class CertError(ValueError):
    """A certificate directory, name, role or validity is not usable; the message says which."""


def legs_of_name(name: str) -> tuple[int, ...] | None:
    """The legs a leg node's name covers (``leg3`` -> (3,), ``legs0-2`` -> (0, 1, 2)), None otherwise."""
    m = _LEG_ONE.match(name)
    if m:
        return (int(m.group(1)),)
    m = _LEG_RANGE.match(name)
    if m and int(m.group(1)) < int(m.group(2)):
        return tuple(range(int(m.group(1)), int(m.group(2)) + 1))
    return None


def leg_cert_name(legs: Sequence[int]) -> str:
    """The name a leg process serving ``legs`` presents (``leg3``, ``legs0-1``).

    Raises:
        CertError: the legs are not one consecutive, increasing run.
    """
    legs = list(legs)
    if not legs or legs != list(range(legs[0], legs[0] + len(legs))):
        raise CertError(f"a leg certificate covers one run of consecutive legs (e.g. 0 1 2), got {legs}")
    return f"leg{legs[0]}" if len(legs) == 1 else f"legs{legs[0]}-{legs[-1]}"


def role_of_name(name: str) -> str:
    """The role a certificate name stands for (:data:`ROLES`)."""
    if name in ("host", "plant"):
        return name
    if legs_of_name(name) is not None:
        return "leg"
    return "monitor"


def check_name_for_role(name: str, role: str) -> str:
    """Check that ``name`` can be the common name of a ``role`` certificate.

    Raises:
        CertError: unknown role, a name that is not a key chunk, or a name that says another role.
    """
    if role not in ROLES:
        raise CertError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    try:
        validate_name(name, "certificate name")
    except ValueError as exc:
        raise CertError(str(exc)) from None
    if role in ("host", "plant") and name != role:
        raise CertError(f"a {role} certificate must be named {role!r} (the name is what the access rules "
                        f"match), got {name!r}")
    if role == "leg" and legs_of_name(name) is None:
        raise CertError(f"a leg certificate must be named leg<i> or legs<a>-<b> with a < b (the legs it may "
                        f"command), got {name!r}")
    if role == "monitor" and _RESERVED.match(name):
        raise CertError(f"a monitor certificate may not be named {name!r}: host, plant, leg<i> and legs<a>-<b> "
                        "are the robot nodes' names")
    return name


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` created with mode 0600 (never readable by others, even briefly)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, KEY_MODE)
    try:
        os.fchmod(fd, KEY_MODE)
        os.write(fd, data)
    finally:
        os.close(fd)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _check_days(days: float, what: str) -> None:
    if not isinstance(days, (int, float)) or isinstance(days, bool) or not days > 0 or days > 36500:
        raise CertError(f"{what} validity must be a number of days in (0, 36500], got {days!r}")


def fingerprint(cert: x509.Certificate) -> str:
    """SHA-256 fingerprint of a certificate, as colon-separated hex."""
    return cert.fingerprint(hashes.SHA256()).hex(":")


@dataclass(frozen=True)
class IssuedCert:
    """Where a command wrote a certificate and its key, and what the certificate says."""

    name: str
    """Common name."""
    role: str
    """Role (:data:`ROLES`)."""
    cert_path: Path
    """The certificate (PEM)."""
    key_path: Path
    """The private key (PEM, mode 0600)."""
    not_after: dt.datetime
    """End of validity (UTC)."""
    sans: tuple[str, ...]
    """Subject alternative names."""
    fingerprint: str
    """SHA-256 fingerprint of the certificate."""


def init_ca(directory: str | Path, robot: str = "naza", days: float = DEFAULT_CA_DAYS,
            overwrite: bool = False) -> IssuedCert:
    """Create a robot's CA in ``directory`` (made with mode 0700 if missing).

    Raises:
        CertError: a CA is already there (unless ``overwrite``), or a bad robot name or validity.
    """
    _check_days(days, "CA")
    try:
        validate_name(robot, "robot name")
    except ValueError as exc:
        raise CertError(str(exc)) from None
    d = Path(directory)
    d.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    cert_path, key_path = d / CA_CERT, d / CA_KEY
    if not overwrite and (cert_path.exists() or key_path.exists()):
        raise CertError(f"{d} already holds a CA ({CA_CERT} / {CA_KEY}); a new one would orphan every "
                        "certificate it signed (pass --force to replace it)")
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "BIT-NAZA"),
                      x509.NameAttribute(NameOID.COMMON_NAME, f"BIT-NAZA robot {robot} CA")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return IssuedCert(cert.subject.rfc4514_string(), "ca", cert_path, key_path, cert.not_valid_after_utc, (),
                      fingerprint(cert))


def load_ca(directory: str | Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """The CA certificate and key of ``directory``.

    Raises:
        CertError: no CA there (run ``naza certs init``), or its key is readable by others.
    """
    d = Path(directory)
    cert_path, key_path = d / CA_CERT, d / CA_KEY
    if not cert_path.is_file() or not key_path.is_file():
        raise CertError(f"{d} holds no CA ({CA_CERT} and {CA_KEY}); create one with `naza certs init {d}`")
    check_key_mode(key_path)
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertError(f"{key_path} is not an EC private key")
    return cert, key


def check_key_mode(path: Path) -> None:
    """Refuse a private key that group or others may read (as ssh does).

    Raises:
        CertError: the key's mode gives group or others any access.
    """
    mode = path.stat().st_mode & 0o777
    if mode & 0o077:
        raise CertError(f"private key {path} has mode {mode:04o}: group or others can read it; "
                        f"`chmod 600 {path}`")


def _san(entry: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(entry))
    except ValueError:
        pass
    if not re.fullmatch(r"[A-Za-z0-9](?:[A-Za-z0-9\-.]{0,251}[A-Za-z0-9])?", entry):
        raise CertError(f"--host {entry!r} is neither an IP address nor a DNS name")
    return x509.DNSName(entry)


def issue(directory: str | Path, name: str, role: str, hosts: Sequence[str] = (), days: float = DEFAULT_NODE_DAYS,
          overwrite: bool = False, not_before: dt.datetime | None = None) -> IssuedCert:
    """Issue ``name``'s certificate and key for ``role``, signed by the CA of ``directory``.

    Args:
        directory: the certificate directory (holding the CA).
        name: the node name, which is the certificate's common name (:func:`check_name_for_role`).
        role: one of :data:`ROLES`.
        hosts: extra subject alternative names (the machine's DNS names or IP addresses) besides
            ``127.0.0.1`` and ``localhost``.
        days: validity (days).
        overwrite: replace an existing certificate of that name.
        not_before: start of validity (UTC; default now). A past start with a short validity makes
            an expired certificate, for tests.

    Raises:
        CertError: no CA, a name that does not fit the role, a bad host or validity, or the
            certificate exists already (unless ``overwrite``).
    """
    check_name_for_role(name, role)
    _check_days(days, "certificate")
    d = Path(directory)
    ca_cert, ca_key = load_ca(d)
    cert_path, key_path = d / f"{name}.crt", d / f"{name}.key"
    if not overwrite and (cert_path.exists() or key_path.exists()):
        raise CertError(f"{d} already holds a certificate for {name!r}; pass --force to replace it")
    sans = tuple(dict.fromkeys([*LOOPBACK_SANS, *hosts]))
    key = ec.generate_private_key(ec.SECP256R1())
    start = not_before or (dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5))
    subject = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "BIT-NAZA"),
                         x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role),
                         x509.NameAttribute(NameOID.COMMON_NAME, name)])
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(ca_cert.subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(start + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=True, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName([_san(s) for s in sans]), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    _write_private(key_path, _key_pem(key))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return IssuedCert(name, role, cert_path, key_path, cert.not_valid_after_utc, sans, fingerprint(cert))


def read_cert(path: str | Path) -> x509.Certificate:
    """A PEM certificate file.

    Raises:
        CertError: missing or not a PEM certificate.
    """
    p = Path(path)
    try:
        return x509.load_pem_x509_certificate(p.read_bytes())
    except FileNotFoundError:
        raise CertError(f"certificate {p} does not exist") from None
    except ValueError as exc:
        raise CertError(f"{p} is not a PEM certificate: {exc}") from None


def common_name(cert: x509.Certificate) -> str:
    """The certificate's subject common name ('' when it has none)."""
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def describe(directory: str | Path) -> list[dict[str, object]]:
    """One row per certificate in ``directory``: name, role, validity, SANs, fingerprint, key file mode.

    Nothing secret is read: a key file is only stat()-ed.
    """
    d = Path(directory)
    rows: list[dict[str, object]] = []
    for crt in sorted(d.glob("*.crt")):
        cert = read_cert(crt)
        try:
            sans = [str(v) for v in cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
                    .get_values_for_type(x509.DNSName)]
            sans += [str(v) for v in cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
                     .get_values_for_type(x509.IPAddress)]
        except x509.ExtensionNotFound:
            sans = []
        key = crt.with_suffix(".key")
        cn = common_name(cert)
        rows.append({"file": crt.name, "name": cn, "role": "ca" if crt.name == CA_CERT else role_of_name(cn),
                     "not_after": cert.not_valid_after_utc.isoformat(), "sans": sans,
                     "fingerprint": fingerprint(cert),
                     "key": f"{key.name} {key.stat().st_mode & 0o777:04o}" if key.exists() else "-"})
    return rows


__all__ = ["CA_CERT", "CA_KEY", "ROLES", "CertError", "IssuedCert", "check_key_mode", "check_name_for_role",
           "common_name", "describe", "fingerprint", "init_ca", "issue", "leg_cert_name", "legs_of_name",
           "load_ca", "read_cert", "role_of_name"]
