"""[runtime.security]: the translation to Zenoh config, and real TLS, user/password and access
rules on a router over loopback (certificates made by the test with the openssl CLI)."""

from __future__ import annotations

import asyncio
import json
import queue
import signal
import subprocess
import threading
import time
from pathlib import Path

import msgspec
import pytest
import zenoh

from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.config import ConfigError, load_config
from moka_rt.runtime.group import group_session_config
from moka_rt.runtime.launcher import Launcher
from moka_rt.runtime.router import router_session_config
from moka_rt.runtime.security import (
    AuthConfig,
    SecurityConfig,
    SecurityConfigError,
    TlsConfig,
    access_control,
    exposure_warnings,
    password_variable,
    read_dictionary_users,
    session_settings,
    validate_security,
    zenoh_security_settings,
)
from tests.kernel_harness import REPO, child_env, free_port, moka_rt, spawn, write_config

GROUPS = {
    "world": ["sim"],
    "control": ["controller"],
    "perception": ["perception", "grasping"],
    "episode": ["orchestrator"],
}
ROBOT_RULES = SecurityConfig(
    auth=AuthConfig(dictionary_file="users.txt"),
    robot_command_writers=["controller"],
    robot_state_writers=["sim"],
)

ROBOT_RULES_TLS = msgspec.structs.replace(
    ROBOT_RULES, tls=TlsConfig(root_ca="ca.pem", certificate="c.pem", private_key="k.pem")
)


# -- the translation (pure) ----------------------------------------------------------------------


def test_writers_become_deny_rules_for_every_other_known_user():
    acl = access_control(ROBOT_RULES, "moka", GROUPS, users=["world", "operator"])
    assert acl is not None and acl["enabled"] and acl["default_permission"] == "allow"
    rules = {r["key_exprs"][0]: r for r in acl["rules"]}
    assert set(rules) == {"moka/robot/command", "moka/robot/state"}
    for rule in rules.values():
        assert rule["permission"] == "deny" and rule["flows"] == ["ingress"]
        assert rule["messages"] == ["put", "delete"]
    subjects = {s["id"]: s for s in acl["subjects"]}
    policies = {p["rules"][0]: p["subjects"] for p in acl["policies"]}
    (command_subject,) = policies[rules["moka/robot/command"]["id"]]
    (state_subject,) = policies[rules["moka/robot/state"]["id"]]
    assert subjects[command_subject]["usernames"] == [
        "world",
        "perception",
        "episode",
        "router",
        "operator",
    ]
    assert "world" not in subjects[state_subject]["usernames"]
    assert "control" in subjects[state_subject]["usernames"]


def test_mutual_tls_identifies_by_certificate_common_name():
    security = SecurityConfig(
        tls=TlsConfig(
            root_ca="ca.pem", certificate="{name}.pem", private_key="{name}.key", mutual=True
        ),
        robot_command_writers=["control"],
    )
    acl = access_control(security, "ns", GROUPS)
    assert acl is not None
    (subject,) = acl["subjects"]
    assert "usernames" not in subject
    assert subject["cert_common_names"] == ["world", "perception", "episode", "router"]
    group = zenoh_security_settings(
        security, role="group", name="control", namespace="ns", groups=GROUPS
    )
    assert group == {
        "transport/link/tls/root_ca_certificate": "ca.pem",
        "transport/link/tls/verify_name_on_connect": True,
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/connect_certificate": "control.pem",
        "transport/link/tls/connect_private_key": "control.key",
    }
    router = zenoh_security_settings(
        security, role="router", name="router", namespace="ns", groups=GROUPS
    )
    assert router["transport/link/tls/listen_certificate"] == "router.pem"
    assert router["transport/link/tls/enable_mtls"] is True
    assert router["access_control"] == acl


def test_a_group_authenticates_as_its_name_with_the_password_from_its_variable():
    env = {"MOKA_RT_PASSWORD_CONTROL": "s3cret"}
    settings = session_settings(
        ROBOT_RULES, role="group", name="control", namespace="moka", groups=GROUPS, environ=env
    )
    assert settings == {
        "transport/auth/usrpwd/user": "control",
        "transport/auth/usrpwd/password": "s3cret",
    }
    with pytest.raises(SecurityConfigError, match="MOKA_RT_PASSWORD_WORLD, which is not set"):
        session_settings(
            ROBOT_RULES, role="group", name="world", namespace="moka", groups=GROUPS, environ=env
        )
    assert password_variable("PW_{USER}", "arm-2") == "PW_ARM_2"
    assert (
        session_settings(SecurityConfig(), role="group", name="x", namespace="m", groups=GROUPS)
        == {}
    )


def test_bad_security_settings_say_what_exists():
    with pytest.raises(SecurityConfigError) as err:
        validate_security(
            msgspec.structs.replace(ROBOT_RULES, robot_command_writers=["contoller"]),
            GROUPS,
            "client",
        )
    assert "robot_command_writers: 'contoller' is neither an actor nor a group" in str(err.value)
    assert "controller" in str(err.value) and "control" in str(err.value)
    no_identity = SecurityConfig(robot_state_writers=["sim"])
    with pytest.raises(SecurityConfigError, match="writer rules need an identity"):
        validate_security(no_identity, GROUPS, "client")
    with pytest.raises(SecurityConfigError, match=r"runtime\.mode = 'client'"):
        validate_security(ROBOT_RULES, GROUPS, "peer")


def test_dictionary_users_are_read_without_the_passwords(tmp_path):
    path = tmp_path / "users.txt"
    path.write_text("control:pw1\n\nworld:pw:with:colons\n")
    assert read_dictionary_users(path) == ["control", "world"]
    path.write_text("control-without-password\n")
    with pytest.raises(SecurityConfigError, match=r"users.txt:1: expected a 'user:password'"):
        read_dictionary_users(path)
    with pytest.raises(SecurityConfigError, match="no such file"):
        read_dictionary_users(tmp_path / "absent.txt")


@pytest.mark.parametrize(
    ("endpoint", "security", "expected"),
    [
        ("tcp/0.0.0.0:7447", SecurityConfig(), "without TLS"),
        ("tcp/[::]:7447", SecurityConfig(), "without TLS"),
        ("udp/192.168.1.5:7447#iface=eth0", ROBOT_RULES, "without TLS"),
        ("tls/0.0.0.0:7447", SecurityConfig(), "without client authentication"),
        ("tls/10.0.0.2:7447", ROBOT_RULES, None),
        ("tcp/127.0.0.1:7447", SecurityConfig(), None),
        ("tcp/localhost:7447", SecurityConfig(), None),
        ("tcp/[::1]:7447", SecurityConfig(), None),
        ("tcp/127.0.0.1:7447", ROBOT_RULES_TLS, "not a tls/ endpoint"),
        ("unixsock-stream//tmp/moka.sock", SecurityConfig(), None),
    ],
)
def test_exposed_endpoints_are_named(endpoint, security, expected):
    warnings = exposure_warnings([endpoint], [], security)
    if expected is None:
        assert warnings == []
    else:
        (warning,) = warnings
        assert endpoint in warning and expected in warning


def test_the_security_table_is_validated_like_the_rest(tmp_path):
    base = '[groups.a]\nactors = ["echo"]\n'
    path = write_config(tmp_path / "c.toml", "[runtime.security.tls]\nca = 'x'\n" + base)
    with pytest.raises(ConfigError) as err:
        load_config(path, resolve_actors=False)
    assert "unknown key 'runtime.security.tls.ca'" in str(err.value)
    assert "root_ca" in str(err.value) and str(path) in str(err.value)
    path.write_text(
        "[runtime.security]\nrobot_command_writers = ['nobody']\n[runtime.security.auth]\n" + base
    )
    with pytest.raises(SecurityConfigError, match=rf"{path}: .*'nobody' is neither"):
        load_config(path, resolve_actors=False)


# -- real Zenoh over loopback ---------------------------------------------------------------------


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=30)


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    """A CA and certificates (common name = the name, valid for 127.0.0.1) for the router and
    two groups."""
    out = tmp_path_factory.mktemp("certs")
    curve = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl(
        "req",
        "-x509",
        *curve,
        "-keyout",
        f"{out}/ca-key.pem",
        "-out",
        f"{out}/ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=moka-test-ca",
    )
    ext = out / "leaf.ext"
    ext.write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "extendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name in ("router", "control", "world"):
        _openssl(
            "req",
            *curve,
            "-keyout",
            f"{out}/{name}-key.pem",
            "-out",
            f"{out}/{name}.csr",
            "-subj",
            f"/CN={name}",
        )
        _openssl(
            "x509",
            "-req",
            "-in",
            f"{out}/{name}.csr",
            "-CA",
            f"{out}/ca.pem",
            "-CAkey",
            f"{out}/ca-key.pem",
            "-CAcreateserial",
            "-out",
            f"{out}/{name}.pem",
            "-days",
            "2",
            "-extfile",
            str(ext),
        )
    return out


PASSWORDS = {"MOKA_RT_PASSWORD_CONTROL": "pw-control", "MOKA_RT_PASSWORD_WORLD": "pw-world"}

SECURE = """
[runtime]
namespace = "{ns}"
listen = ["tls/127.0.0.1:{port}"{more_listen}]
lease_ms = 1000
zenoh = {{ "connect/timeout_ms" = 3000, "connect/exit_on_failure" = true }}

[runtime.security]
robot_command_writers = ["controller"]
robot_state_writers = ["sim"]

[runtime.security.tls]
root_ca = "{certs}/ca.pem"
certificate = "{certs}/{{name}}.pem"
private_key = "{certs}/{{name}}-key.pem"
mutual = {mutual}
{auth}

[groups.world]
actors = ["sim"]
remote = true

[groups.control]
actors = ["controller"]
remote = true
"""


def secure_config(tmp_path: Path, certs: Path, *, mutual: bool, more_listen: str = ""):
    users = tmp_path / "users.txt"
    users.write_text("control:pw-control\nworld:pw-world\n")
    auth = "" if mutual else f'[runtime.security.auth]\ndictionary_file = "{users}"\n'
    port = free_port()
    path = write_config(
        tmp_path / "secure.toml",
        SECURE.format(
            ns=f"s{port}",
            port=port,
            certs=certs,
            mutual=str(mutual).lower(),
            auth=auth,
            more_listen=more_listen,
        ),
    )
    return load_config(path, resolve_actors=False), port


async def _open(conf: zenoh.Config) -> Bus | str:
    """A session, or the error text when it is refused (within a bounded time)."""
    loop = asyncio.get_running_loop()
    try:
        return await asyncio.wait_for(asyncio.to_thread(Bus.open, conf, loop), 10)
    except zenoh.ZError as exc:
        return str(exc)


@pytest.mark.parametrize("mutual", [False, True], ids=["tls+password", "mutual-tls"])
async def test_strangers_are_refused_and_only_writers_reach_the_robot(tmp_path, certs, mutual):
    loaded, port = secure_config(tmp_path, certs, mutual=mutual)
    ns = loaded.runtime.namespace
    plain = {"connect/timeout_ms": 3000, "connect/exit_on_failure": True}
    router = Bus.open(router_session_config(loaded), asyncio.get_running_loop())
    opened: list[Bus] = []
    try:
        tls = session_settings(
            loaded.runtime.security,
            role="group",
            name="world",
            namespace=ns,
            groups=loaded.group_actors(),
            environ=PASSWORDS,
        )
        without_ca = {k: v for k, v in tls.items() if "root_ca" not in k}
        strangers = {
            "no CA certificate": zenoh_config(
                mode="client", connect=[f"tls/127.0.0.1:{port}"], extra=plain, security=without_ca
            ),
            "no credentials": zenoh_config(
                mode="client",
                connect=[f"tls/127.0.0.1:{port}"],
                extra=plain,
                security={
                    k: v for k, v in tls.items() if "usrpwd" not in k and "connect_" not in k
                },
            ),
        }
        if not mutual:
            strangers["wrong password"] = group_session_config(
                loaded, group="world", environ={"MOKA_RT_PASSWORD_WORLD": "guess"}
            )
        started = time.monotonic()
        results = await asyncio.gather(*(_open(c) for c in strangers.values()))
        for what, result in zip(strangers, results, strict=True):
            if isinstance(result, Bus):
                opened.append(result)
            assert isinstance(result, str), f"a session with {what} connected"
        assert time.monotonic() - started < 9, "refusals must not hang"

        control = await _open(group_session_config(loaded, group="control", environ=PASSWORDS))
        world = await _open(group_session_config(loaded, group="world", environ=PASSWORDS))
        watcher = await _open(group_session_config(loaded, group="world", environ=PASSWORDS))
        for bus in (control, world, watcher):
            assert isinstance(bus, Bus), bus
            opened.append(bus)
        got: list[tuple[str, bytes]] = []
        watcher.subscribe_keyed(f"{ns}/robot/**", lambda k, p: got.append((k, p)))
        await asyncio.sleep(0.5)
        world.put(f"{ns}/robot/command", b"command from world")
        control.put(f"{ns}/robot/state", b"state from control")
        control.put(f"{ns}/robot/command", b"command from control")
        world.put(f"{ns}/robot/state", b"state from world")
        deadline = time.monotonic() + 5
        while len(got) < 2 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        assert sorted(got) == [
            (f"{ns}/robot/command", b"command from control"),
            (f"{ns}/robot/state", b"state from world"),
        ]
    finally:
        for bus in opened:
            bus.close()
        router.close()


def _lines(proc: subprocess.Popen[str]) -> queue.Queue[str]:
    lines: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        for line in proc.stdout:
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    return lines


def _wait_for(lines: queue.Queue[str], text: str, seen: list[str], timeout: float = 20) -> None:
    deadline = time.monotonic() + timeout
    while not any(text in line for line in seen):
        remaining = deadline - time.monotonic()
        assert remaining > 0, f"no {text!r} in: {''.join(seen)}"
        try:
            seen.append(lines.get(timeout=remaining))
        except queue.Empty:
            continue


async def test_router_command_serves_tls_warns_about_plain_endpoints_and_stops(tmp_path, certs):
    plain_port = free_port()
    loaded, port = secure_config(
        tmp_path, certs, mutual=False, more_listen=f', "tcp/0.0.0.0:{plain_port}"'
    )
    with spawn(moka_rt("router", str(loaded.path))) as proc:
        lines, seen = _lines(proc), []
        _wait_for(lines, "router listening", seen)
        text = "".join(seen)
        assert f"listening on tcp/0.0.0.0:{plain_port}: a non-loopback address without TLS" in text
        assert "TLS, user/password, access rules for robot/command, robot/state" in text
        loaded = load_config(
            loaded.path, [f'runtime.listen=["tls/127.0.0.1:{port}"]'], resolve_actors=False
        )
        control = await _open(group_session_config(loaded, group="control", environ=PASSWORDS))
        assert isinstance(control, Bus), control
        try:
            _wait_for(lines, "+ connection tls/127.0.0.1:", seen)
        finally:
            control.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0


TOY = """
[runtime]
namespace = "{ns}"
listen = ["{listen}"]
lease_ms = 1000
job = "caller"
startup_timeout_s = {startup}

[runtime.security]
robot_command_writers = ["caller"]

[runtime.security.tls]
root_ca = "{certs}/ca.pem"
certificate = "{certs}/{{name}}.pem"
private_key = "{certs}/{{name}}-key.pem"

[runtime.security.auth]
dictionary_file = "{users}"

[groups.servers]
actors = ["echo"]
remote = {remote}
classes = {{ echo = "tests.toy_actors:Echo" }}

[groups.clients]
actors = ["caller"]
classes = {{ caller = "tests.toy_actors:Caller" }}

[caller]
calls = 2
"""


def test_run_with_tls_passwords_and_rules(tmp_path, certs):
    users = tmp_path / "users.txt"
    users.write_text("servers:pw-s\nclients:pw-c\n")
    port = free_port()
    cfg = write_config(
        tmp_path / "toy.toml",
        TOY.format(
            ns=f"t{port}",
            listen=f"tls/127.0.0.1:{port}",
            certs=certs,
            users=users,
            startup=30,
            remote="false",
        ),
    )
    env = child_env() | {"MOKA_RT_PASSWORD_SERVERS": "pw-s", "MOKA_RT_PASSWORD_CLIENTS": "pw-c"}
    run = subprocess.run(
        moka_rt("run", str(cfg)), capture_output=True, text=True, timeout=60, cwd=REPO, env=env
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "call 1: echo:hi1" in run.stdout
    missing = subprocess.run(
        moka_rt("run", str(cfg)),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env=child_env(),
    )
    assert missing.returncode == 2
    assert "MOKA_RT_PASSWORD_SERVERS, which is not set" in missing.stdout + missing.stderr


def test_a_group_process_gets_its_own_password_only(tmp_path, certs, monkeypatch):
    cfg = write_config(
        tmp_path / "toy.toml",
        TOY.format(
            ns="e",
            listen="tls/127.0.0.1:7447",
            certs=certs,
            users=tmp_path / "u.txt",
            startup=1,
            remote="false",
        ),
    )
    monkeypatch.setenv("MOKA_RT_PASSWORD_SERVERS", "pw-s")
    monkeypatch.setenv("MOKA_RT_PASSWORD_CLIENTS", "pw-c")
    loaded = load_config(cfg, resolve_actors=False)
    env = Launcher(loaded)._env("servers", loaded.groups["servers"])
    assert env["MOKA_RT_PASSWORD_SERVERS"] == "pw-s" and "MOKA_RT_PASSWORD_CLIENTS" not in env


def test_run_warns_about_a_plain_non_loopback_endpoint(tmp_path, certs):
    users = tmp_path / "users.txt"
    users.write_text("servers:pw-s\nclients:pw-c\n")
    port = free_port()
    cfg = write_config(
        tmp_path / "toy.toml",
        TOY.format(
            ns=f"w{port}",
            listen=f"tcp/0.0.0.0:{port}",
            certs=certs,
            users=users,
            startup=1,
            remote="true",
        ),
    )
    env = child_env() | {"MOKA_RT_PASSWORD_CLIENTS": "pw-c"}
    run = subprocess.run(
        moka_rt("run", str(cfg)), capture_output=True, text=True, timeout=60, cwd=REPO, env=env
    )
    assert f"listening on tcp/0.0.0.0:{port}: a non-loopback address without TLS" in run.stdout
    assert run.returncode == 1, run.stdout + run.stderr


def test_ls_authenticates_on_a_secured_runtime(tmp_path, certs):
    users = tmp_path / "users.txt"
    users.write_text("servers:pw-s\nclients:pw-c\n")
    port = free_port()
    cfg = write_config(
        tmp_path / "toy.toml",
        TOY.format(
            ns=f"l{port}",
            listen=f"tls/127.0.0.1:{port}",
            certs=certs,
            users=users,
            startup=60,
            remote="true",
        ),
    )
    env = child_env() | {"MOKA_RT_PASSWORD_SERVERS": "pw-s", "MOKA_RT_PASSWORD_CLIENTS": "pw-c"}
    with spawn(moka_rt("run", str(cfg)), env=env):
        deadline = time.monotonic() + 30
        rows: list[dict] = []
        while time.monotonic() < deadline and not rows:
            ls = subprocess.run(
                moka_rt("ls", "--config", str(cfg), "--as", "clients", "--json"),
                capture_output=True,
                text=True,
                timeout=30,
                cwd=REPO,
                env=env,
            )
            assert ls.returncode == 0, ls.stderr
            rows = json.loads(ls.stdout)
            time.sleep(0.5)
        assert [r["name"] for r in rows] == ["caller"]
        anonymous = subprocess.run(
            moka_rt("ls", "--config", str(cfg)),
            capture_output=True,
            text=True,
            timeout=30,
            cwd=REPO,
            env=env,
        )
        assert anonymous.returncode == 2 and "--as NAME" in anonymous.stderr
