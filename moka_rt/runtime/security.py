"""Closing a runtime to strangers with Zenoh's own means: TLS, user/password, access control.

``[runtime.security]`` says it in MOKA terms (which actors may write the robot's command and
state); :func:`zenoh_security_settings` translates it into Zenoh JSON5 config paths and values,
purely. The unit of identity is the process: a group authenticates as the user named after the
group (password from an environment variable, never from the config file) and, with mutual TLS,
presents a certificate whose common name is the group's name. The router checks both and
enforces the access rules. :func:`session_settings` adds the shell's part: the password from
the environment, the user names from the router's dictionary file.
"""

from __future__ import annotations

import ipaddress
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import msgspec

from moka_rt.runtime.errors import ConfigError

ROUTER_NAME = "router"
"""The name the router uses for its certificate (``{name}`` in certificate paths)."""
ENCRYPTED_PROTOCOLS = ("tls", "quic")
LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock")
ROBOT_COMMAND = "robot/command"
ROBOT_STATE = "robot/state"


class SecurityConfigError(ConfigError):
    """``[runtime.security]`` is inconsistent or a secret it names is missing."""


class TlsConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """``[runtime.security.tls]``: every endpoint should then be ``tls/HOST:PORT``."""

    root_ca: str
    """PEM of the certificate authority that signed the router's (and groups') certificates."""
    certificate: str
    """PEM certificate of this process; ``{name}`` is replaced by the group's name or
    ``router``. The router's must name its address (subjectAltName)."""
    private_key: str
    """PEM private key of this process, ``{name}`` as for ``certificate``."""
    mutual: bool = False
    """Mutual TLS: the router accepts only clients with a certificate signed by ``root_ca``,
    and a group's certificate common name (its group name) identifies it to the access rules."""
    verify_name: bool = True
    """Check that the router's certificate names the address connected to."""


class AuthConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """``[runtime.security.auth]``: Zenoh user/password authentication."""

    dictionary_file: str = ""
    """The router's file of ``user:password`` lines (needed only where the router runs)."""
    password_env: str = "MOKA_RT_PASSWORD_{USER}"
    """Environment variable holding a process's password; ``{USER}`` is its user name in
    upper case with other characters than letters and digits as ``_``."""
    user: str = ""
    """User of the router when it connects to other routers ("" = it does not authenticate)."""


class SecurityConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """``[runtime.security]``."""

    tls: TlsConfig | None = None
    auth: AuthConfig | None = None
    robot_command_writers: list[str] = msgspec.field(default_factory=list)
    """Actors (or groups) whose process alone may put ``<ns>/robot/command`` (empty = any)."""
    robot_state_writers: list[str] = msgspec.field(default_factory=list)
    """Actors (or groups) whose process alone may put ``<ns>/robot/state`` (empty = any)."""
    writers: dict[str, list[str]] = msgspec.field(default_factory=dict)
    """More keys (relative to the namespace) -> the actors or groups that alone may put them."""

    @property
    def enabled(self) -> bool:
        return bool(self.tls or self.auth or self.protected_keys())

    def protected_keys(self) -> dict[str, list[str]]:
        """Relative key -> writer names, for every key with a writers list."""
        keys = {k: list(v) for k, v in self.writers.items() if v}
        if self.robot_command_writers:
            keys[ROBOT_COMMAND] = list(self.robot_command_writers)
        if self.robot_state_writers:
            keys[ROBOT_STATE] = list(self.robot_state_writers)
        return keys


Role = Literal["router", "group"]


def validate_security(
    security: SecurityConfig, groups: Mapping[str, Sequence[str]], mode: str
) -> None:
    """Raise :class:`SecurityConfigError` unless the settings can be enforced for these groups
    (group name -> its actors) in this Zenoh mode."""
    if not security.enabled:
        return
    if mode != "client":
        raise SecurityConfigError(
            f"runtime.security needs runtime.mode = 'client' (got {mode!r}): the router "
            "authenticates and filters, and peers would talk to each other past it"
        )
    protected = security.protected_keys()
    for key, names in protected.items():
        writer_groups(names, groups, where=_field_of(key))
    if protected and not security.auth and not (security.tls and security.tls.mutual):
        raise SecurityConfigError(
            "runtime.security: writer rules need an identity for each process: set "
            "[runtime.security.auth] (user/password) or runtime.security.tls.mutual = true"
        )


def writer_groups(
    names: Iterable[str], groups: Mapping[str, Sequence[str]], *, where: str = "writers"
) -> list[str]:
    """The groups whose processes run the named actors (a group's own name also counts)."""
    owner = {actor: group for group, actors in groups.items() for actor in actors}
    out: list[str] = []
    for name in names:
        group = owner.get(name) or (name if name in groups else None)
        if group is None:
            raise SecurityConfigError(
                f"runtime.security.{where}: {name!r} is neither an actor nor a group; actors: "
                f"{', '.join(sorted(owner)) or 'none'}; groups: {', '.join(groups)}"
            )
        if group not in out:
            out.append(group)
    return out


def access_control(
    security: SecurityConfig,
    namespace: str,
    groups: Mapping[str, Sequence[str]],
    users: Iterable[str] = (),
) -> dict[str, Any] | None:
    """The router's ``access_control`` section, or None when no key is protected.

    Zenoh gives an explicit deny priority over an allow, so "only W may put K" is written as:
    allow by default, and deny put/delete of K arriving (ingress) from every known identity
    that is not W -- the groups, the router, the auth user and ``users`` (the router's
    dictionary). Identities are user names with auth and certificate common names with mutual
    TLS; a stranger has neither and cannot connect at all.
    """
    protected = security.protected_keys()
    if not protected:
        return None
    known = [*groups, ROUTER_NAME]
    if security.auth and security.auth.user:
        known.append(security.auth.user)
    known += list(users)
    known = list(dict.fromkeys(known))
    by_user = security.auth is not None
    by_cert = security.tls is not None and security.tls.mutual
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for key, names in protected.items():
        allowed = writer_groups(names, groups, where=_field_of(key))
        others = [n for n in known if n not in allowed]
        if not others:
            continue
        rule_id = f"only {','.join(allowed)} put {key}"
        rules.append(
            {
                "id": rule_id,
                "messages": ["put", "delete"],
                "flows": ["ingress"],
                "permission": "deny",
                "key_exprs": [f"{namespace}/{key}"],
            }
        )
        ids = []
        if by_user:
            ids.append(f"users not writing {key}")
            subjects.append({"id": ids[-1], "usernames": others})
        if by_cert:
            ids.append(f"certificates not writing {key}")
            subjects.append({"id": ids[-1], "cert_common_names": others})
        policies.append({"id": f"policy {key}", "rules": [rule_id], "subjects": ids})
    if not rules:
        return None
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def zenoh_security_settings(
    security: SecurityConfig,
    *,
    role: Role,
    name: str,
    namespace: str,
    groups: Mapping[str, Sequence[str]],
    password: str | None = None,
    users: Iterable[str] = (),
) -> dict[str, Any]:
    """Zenoh JSON5 paths -> values for one session: the router (``name`` = ``router``) or a
    group (``name`` = the group, also its user name and certificate common name)."""
    out: dict[str, Any] = {}
    tls = security.tls
    if tls is not None:
        base = "transport/link/tls/"
        cert = tls.certificate.replace("{name}", name)
        key = tls.private_key.replace("{name}", name)
        out[base + "root_ca_certificate"] = tls.root_ca
        out[base + "verify_name_on_connect"] = tls.verify_name
        # Both sides: the listener then demands a certificate, the connector sends its own.
        out[base + "enable_mtls"] = tls.mutual
        if role == "router":
            out[base + "listen_certificate"] = cert
            out[base + "listen_private_key"] = key
        if tls.mutual:
            out[base + "connect_certificate"] = cert
            out[base + "connect_private_key"] = key
    auth = security.auth
    if auth is not None:
        base = "transport/auth/usrpwd/"
        if role == "router":
            if auth.dictionary_file:
                out[base + "dictionary_file"] = auth.dictionary_file
            user = auth.user
        else:
            user = name
        if user and password is not None:
            out[base + "user"] = user
            out[base + "password"] = password
    if role == "router":
        acl = access_control(security, namespace, groups, users)
        if acl is not None:
            out["access_control"] = acl
    return out


def password_variable(template: str, user: str) -> str:
    """The environment variable that holds ``user``'s password."""
    return template.replace("{USER}", re.sub(r"[^A-Za-z0-9]", "_", user).upper())


def session_settings(
    security: SecurityConfig,
    *,
    role: Role,
    name: str,
    namespace: str,
    groups: Mapping[str, Sequence[str]],
    environ: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """:func:`zenoh_security_settings` with the password read from the environment and, for
    the router, the user names of its dictionary file; raise :class:`SecurityConfigError`
    naming what is missing."""
    if not security.enabled:
        return {}
    environ = os.environ if environ is None else environ
    password = None
    users: list[str] = []
    auth = security.auth
    if auth is not None:
        user = name if role == "group" else auth.user
        if user:
            password = read_password(auth, user, environ)
        if role == "router":
            if not auth.dictionary_file:
                raise SecurityConfigError(
                    "runtime.security.auth.dictionary_file: the router needs the file of "
                    "user:password lines it checks clients against"
                )
            users = read_dictionary_users(auth.dictionary_file)
    return zenoh_security_settings(
        security,
        role=role,
        name=name,
        namespace=namespace,
        groups=groups,
        password=password,
        users=users,
    )


def read_password(auth: AuthConfig, user: str, environ: Mapping[str, str]) -> str:
    variable = password_variable(auth.password_env, user)
    password = environ.get(variable)
    if not password:
        raise SecurityConfigError(
            f"runtime.security.auth: user {user!r} reads its password from the environment "
            f"variable {variable}, which is not set"
        )
    return password


def read_dictionary_users(path: str | Path) -> list[str]:
    """The user names of a Zenoh ``user:password`` dictionary file (never the passwords)."""
    try:
        lines = Path(path).read_text().splitlines()
    except FileNotFoundError:
        raise SecurityConfigError(
            f"runtime.security.auth.dictionary_file: no such file {str(path)!r}"
        ) from None
    users = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        user, sep, _ = line.partition(":")
        if not sep or not user:
            raise SecurityConfigError(
                f"{path}:{number}: expected a 'user:password' line (the line is not shown)"
            )
        users.append(user)
    return users


def exposure_warnings(
    listen: Iterable[str], connect: Iterable[str], security: SecurityConfig
) -> list[str]:
    """One line per endpoint that strangers could use: plain (not TLS) on a non-loopback
    address, plain although TLS is configured, or TLS that any client trusting the CA may
    join."""
    out = []
    identity = security.auth is not None or (security.tls is not None and security.tls.mutual)
    for verb, endpoints in (("listening on", listen), ("connecting to", connect)):
        for endpoint in endpoints:
            protocol, host = _split_endpoint(endpoint)
            if protocol in LOCAL_PROTOCOLS:
                continue
            loopback = _is_loopback(host)
            if protocol not in ENCRYPTED_PROTOCOLS and not loopback:
                out.append(
                    f"{verb} {endpoint}: a non-loopback address without TLS; anyone on that "
                    "network can read and write every key (use tls/ endpoints and "
                    "[runtime.security.tls])"
                )
            elif protocol not in ENCRYPTED_PROTOCOLS and security.tls is not None:
                out.append(
                    f"{verb} {endpoint}: [runtime.security.tls] is set but this is not a tls/ "
                    "endpoint, so its traffic is not encrypted"
                )
            elif not loopback and verb == "listening on" and not identity:
                out.append(
                    f"{verb} {endpoint} without client authentication: any client that "
                    "trusts the CA may join (set [runtime.security.auth] or tls.mutual)"
                )
    return out


def _split_endpoint(endpoint: str) -> tuple[str, str]:
    protocol, _, rest = endpoint.partition("/")
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if address.startswith("["):
        return protocol, address[1:].partition("]")[0]
    return protocol, address.rpartition(":")[0] if ":" in address else address


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _field_of(key: str) -> str:
    return {ROBOT_COMMAND: "robot_command_writers", ROBOT_STATE: "robot_state_writers"}.get(
        key, f"writers.{key}"
    )
