"""A node's credentials for a run, as Zenoh config: user/password, mutual TLS, access control.

Made by deploy/launch/credentials.py in `<run>/credentials/` (or copied to another host: `ca.pem` and
the role's own `<role>.pem`, `.key`, `.password`; a process that accepts links also needs
`acl.json`, and a router `users.txt`).  Whoever accepts a link applies the access control
(bus/access.py) to it, for the role that link authenticated:

    router topology   every client logs in with its role's password (Zenoh usrpwd), checked by
                      the router, which alone holds the dictionary; plain TCP on loopback, or
                      mutual TLS on top with `tasknet up --tls` (runs across hosts)
    peer, graph       mutual TLS: both ends present a certificate of the run's CA and learn the
                      other's role from its common name (a login would tell only the accepting
                      end who the other is, and every peer would hold every role's password)

The scheme of a node's endpoints says which: `tls/...` endpoints use its certificate.
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from tasknet.bus.access import only_subjects

CA_FILE = "ca.pem"
USERS_FILE = "users.txt"
ACL_FILE = "acl.json"
SCHEME = "tls"        # the endpoint scheme of a secure run (an insecure one: tcp)
# `tasknet up --audit`: Zenoh 1.10 counts no access-control drops (its stats feature is not in the
# Python wheel) and logs each decision, allowed ones too, only at trace level: an audit run has every
# process that enforces the rules log them (deploy/launch/audit.py counts the denials per role afterwards)
AUDIT_ENV = "TASKNET_AUDIT"
AUDIT_LOG_FILTER = "warn,zenoh::net::routing::interceptor::access_control=trace"
_audit_started = False


class CredentialsError(ValueError):
    """A credentials folder that cannot serve: one line, naming the file."""


def file_stem(role: str) -> str:
    """'sensor/3' -> 'sensor-3' (file names and Zenoh user names)."""
    return role.replace("/", "-")


def role_of_user(user: str) -> str:
    """'sensor-3' -> 'sensor/3' (file_stem's inverse)."""
    return user.replace("-", "/", 1) if user.startswith("sensor-") else user


def scheme(tls: bool) -> str:
    return SCHEME if tls else "tcp"


def uses_tls(endpoints: list[str]) -> bool:
    """Whether these endpoints are TLS ones; a mix of schemes is refused (CredentialsError)."""
    schemes = {ep.split("/", 1)[0] for ep in endpoints} - {"unixsock-stream"}
    if len(schemes) > 1:
        raise CredentialsError(f"endpoints {', '.join(endpoints)}: one scheme for all, tcp/ or {SCHEME}/")
    return schemes == {SCHEME}


@dataclass(frozen=True)
class Credentials:
    folder: Path
    role: str            # who this process is: a role, "recorder", "router" or "control"
    tls: bool = True     # present its certificate (its endpoints are tls/)
    login: bool = True   # a client logs in with its password: to a router (a peer has no dictionary)
    link_roles: frozenset[str] | None = None   # the only roles it links with (graph); None: any of the run

    @classmethod
    def for_node(cls, folder: Path, role: str, mode: str, endpoints: list[str],
                 login: bool | None = None, link_roles: Iterable[str] | None = None) -> Credentials:
        """A node's credentials for its endpoints: TLS if they are tls/; a client logs in (unless told)."""
        tls = uses_tls(endpoints)
        if mode == "peer" and not tls:
            raise CredentialsError(f"a peer's identity is its certificate: use {SCHEME}/ endpoints, "
                                   f"got {', '.join(endpoints) or 'none'}")
        return cls(folder, role, tls=tls, login=mode == "client" if login is None else login,
                   link_roles=None if link_roles is None else frozenset(link_roles))

    def path(self, name: str) -> Path:
        return self.folder / name

    def _need(self, name: str, secret: bool) -> str:
        path = self.path(name)
        try:
            mode = path.stat().st_mode
        except OSError:
            raise CredentialsError(f"credentials: {path} is missing (a role needs its own "
                                   f"{file_stem(self.role)}.password, and with tls/ {CA_FILE} and its "
                                   f"{file_stem(self.role)}.pem and .key)") from None
        if secret and mode & (stat.S_IRWXG | stat.S_IRWXO):   # (a user may copy them carelessly)
            raise CredentialsError(f"credentials: {path} is readable by others (mode {stat.S_IMODE(mode):o}); "
                                   f"chmod 600 it")
        return str(path)

    def check(self) -> None:
        """Every file this role needs is there, its secrets private: raises CredentialsError."""
        stem = file_stem(self.role)
        if self.tls:
            self._need(CA_FILE, False)
            self._need(f"{stem}.pem", False)
            self._need(f"{stem}.key", True)
        if self.login:
            self._need(f"{stem}.password", True)

    def tls_config(self) -> dict:
        """transport/link/tls: present this role's certificate on both ends, trust only the run's CA.

        Names are not checked against hosts: a certificate of this run's CA is the identity, and the
        same certificate serves on any host (tasknet node on another machine)."""
        stem = file_stem(self.role)
        cert, key = self._need(f"{stem}.pem", False), self._need(f"{stem}.key", True)
        return {"root_ca_certificate": self._need(CA_FILE, False), "enable_mtls": True,
                "listen_certificate": cert, "listen_private_key": key,
                "connect_certificate": cert, "connect_private_key": key,
                "verify_name_on_connect": False}

    def password_login(self) -> dict:
        """transport/auth/usrpwd of a client: its role's user name and password."""
        password = self._text(f"{file_stem(self.role)}.password", True).strip()
        return {"user": file_stem(self.role), "password": password}

    def _text(self, name: str, secret: bool) -> str:
        """A credential file's text (a regular UTF-8 file of at most 1 MiB), or one line naming it."""
        from tasknet.model.validate import ScenarioError, read_text_file

        try:
            return read_text_file(self._need(name, secret), "credential file", 2**20)
        except ScenarioError as exc:
            raise CredentialsError(f"credentials: {exc}") from None

    def users(self) -> dict:
        """transport/auth/usrpwd of the router: the dictionary of every role's password."""
        return {"dictionary_file": self._need(USERS_FILE, True)}

    def access_control(self) -> dict:
        try:
            acl = json.loads(self._text(ACL_FILE, False))
        except (ValueError, RecursionError) as exc:
            raise CredentialsError(f"credentials: {self.path(ACL_FILE)} is not readable JSON: {exc}") from None
        if self.link_roles is None:
            return acl
        try:
            return only_subjects(acl, self.link_roles)
        except (KeyError, TypeError) as exc:
            raise CredentialsError(f"credentials: {self.path(ACL_FILE)} is no access_control section: "
                                   f"{exc!r}") from None

    def apply(self, conf: dict, mode: str, accepts_links: bool) -> None:
        """Add TLS, user/password and access control to a Zenoh config dict for `mode`."""
        if self.tls:
            conf.setdefault("transport", {}).setdefault("link", {})["tls"] = self.tls_config()
        auth = conf.setdefault("transport", {}).setdefault("auth", {})
        if mode == "client" and self.login:
            auth["usrpwd"] = self.password_login()
        elif mode == "router":   # checks every login; logs in itself where it links to another router
            auth["usrpwd"] = {**self.users(), **(self.password_login() if self.login else {})}
        if accepts_links:   # the router, and every peer: enforce the rules on each of its links
            conf["access_control"] = self.access_control()
            if os.environ.get(AUDIT_ENV):
                start_audit_log()


def start_audit_log() -> None:
    """Log every access-control decision of this process to its stderr (once per process)."""
    global _audit_started
    if not _audit_started:
        import zenoh

        zenoh.init_log_from_env_or(AUDIT_LOG_FILTER)
        _audit_started = True
