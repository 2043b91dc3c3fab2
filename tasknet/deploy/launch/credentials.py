"""Per-run credentials: a certificate authority, one certificate and one password per role.

`tasknet up` makes them in `<run>/credentials/` (the folder 0700, every file 0600) before any
process starts; each node reads its own (bus/security.py).  The CA's private key is never
written: every certificate the run will need (every role, restarts included) is issued here,
so nobody can mint a new identity for the run afterwards.

    ca.pem                 the run's CA certificate (not secret)
    <role>.pem, .key       the role's certificate (common name = role, e.g. sensor/3) and key
    <role>.password        the role's Zenoh user/password (router topology: the router checks it)
    users.txt              the router's user:password dictionary (only the launcher and the router read it)
    acl.json               the access-control rules (bus/access.py; not secret)
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from tasknet.bus.security import ACL_FILE, CA_FILE, USERS_FILE, file_stem

VALID_DAYS = 30   # a run's credentials outlive any run; a leaked set stops working within a month


def _write_secret(path: Path, data: bytes) -> None:
    """Create path readable by its owner only (never world-readable, not even for a moment)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "tasknet"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_credentials(folder: Path, run_id: str, roles: list[str], acl: dict) -> Path:
    """Issue a CA and a certificate + password per role into `folder`; write users.txt and acl.json."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name(f"tasknet run {run_id} CA")
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                            content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=False,
                                            encipher_only=False, decipher_only=False), critical=True)
               .sign(ca_key, hashes.SHA256()))
    _write_secret(folder / CA_FILE, ca_cert.public_bytes(serialization.Encoding.PEM))
    # every role both listens (router, graph peers) and connects: one certificate for both ends
    sans = x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))])
    usage = x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH])
    users = []
    for role in roles:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(_name(role)).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(sans, critical=False).add_extension(usage, critical=False)
                .sign(ca_key, hashes.SHA256()))
        stem = file_stem(role)
        _write_secret(folder / f"{stem}.pem", cert.public_bytes(serialization.Encoding.PEM))
        _write_secret(folder / f"{stem}.key", _pem(key))
        password = secrets.token_urlsafe(24)
        _write_secret(folder / f"{stem}.password", password.encode())
        users.append(f"{stem}:{password}")
    _write_secret(folder / USERS_FILE, ("\n".join(users) + "\n").encode())
    _write_secret(folder / ACL_FILE, json.dumps(acl, indent=1).encode())
    return folder
