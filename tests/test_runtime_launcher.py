"""``moka-rt run`` end to end: job exit codes, restart on failure, clean shutdown, ls, echo."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import time

from moka_rt import msgs
from tests.kernel_harness import (
    REPO,
    client_context,
    free_port,
    moka_rt,
    pid_alive,
    spawn,
    write_config,
)

RUNTIME = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000
{job}

[groups.servers]
actors = ["echo"]
restart = "on-failure"
max_restarts = 2
backoff_s = 0.2
classes = {{ echo = "tests.toy_actors:Echo" }}

[groups.clients]
actors = ["caller"]
classes = {{ caller = "tests.toy_actors:Caller" }}

[echo]
marker_dir = "{markers}"

[caller]
calls = 2
"""


def make_config(tmp_path, job: bool = True):
    port = free_port()
    ns = f"r{port}"
    markers = tmp_path / "markers"
    markers.mkdir()
    cfg = write_config(
        tmp_path / "rt.toml",
        RUNTIME.format(ns=ns, port=port, markers=markers, job='job = "caller"' if job else ""),
    )
    return port, ns, cfg, markers


def test_run_exits_with_the_job_result(tmp_path):
    _port, _ns, cfg, markers = make_config(tmp_path)
    ok = subprocess.run(
        moka_rt("run", str(cfg)), capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "call 1: echo:hi1" in ok.stdout
    assert list(markers.glob("echo-*.down")), "the echo actor's shutdown ran"
    failed = subprocess.run(
        moka_rt("run", str(cfg), "--set", "caller.fail=true"),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert failed.returncode == 1


def test_bad_configs_stop_the_launch(tmp_path):
    _port, _ns, cfg, _ = make_config(tmp_path)
    bad = subprocess.run(
        moka_rt("run", str(cfg), "--set", "echo.prefx=1"),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert bad.returncode == 2
    assert "unknown key 'echo.prefx'" in bad.stderr and "prefix" in bad.stderr
    assert str(cfg) in bad.stderr
    wrong = subprocess.run(
        moka_rt("run", str(cfg), "--set", 'runtime.lease_ms="soon"'),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert wrong.returncode == 2 and "runtime.lease_ms" in wrong.stderr


async def test_sigkill_is_seen_and_restarted_then_sigterm_cleans_up(tmp_path):
    port, ns, cfg, markers = make_config(tmp_path, job=False)
    with spawn(moka_rt("run", str(cfg))) as launcher:
        async with client_context(port, ns) as ctx:
            await ctx.wait_for_actors(["echo", "caller"], timeout=30)
            first = await ctx.call("echo", "_info", msgs.Empty(), msgs.ActorInfo)
            caller = await ctx.call("caller", "_info", msgs.Empty(), msgs.ActorInfo)
            gone = asyncio.Event()
            back = asyncio.Event()

            def on_change(_key: str, alive: bool) -> None:
                if not alive:
                    gone.set()
                elif gone.is_set():
                    back.set()

            ctx.bus.watch_liveliness(ctx.keys.alive("echo"), on_change, history=False)
            await asyncio.sleep(0.2)
            killed_at = time.monotonic()
            os.kill(first.pid, signal.SIGKILL)
            await asyncio.wait_for(gone.wait(), 5)
            detected = time.monotonic() - killed_at
            await asyncio.wait_for(back.wait(), 20)
            second = await ctx.call("echo", "_info", msgs.Empty(), msgs.ActorInfo)
            assert second.pid != first.pid
            assert detected < 3.0
        launcher.send_signal(signal.SIGTERM)
        started = time.monotonic()
        launcher.wait(timeout=15)
        assert time.monotonic() - started < 10
        output = launcher.stdout.read()
        assert "restart 1/2" in output
        for pid in (second.pid, caller.pid, launcher.pid):
            assert not pid_alive(pid), f"process {pid} left behind"
        assert list(markers.glob(f"echo-{second.pid}.down")), "shutdown ran on SIGTERM"


async def test_ls_and_echo(tmp_path):
    port, ns, cfg, _ = make_config(tmp_path, job=False)
    with spawn(moka_rt("run", str(cfg))):
        async with client_context(port, ns) as ctx:
            await ctx.wait_for_actors(["echo", "caller"], timeout=30)
        ls = subprocess.run(
            moka_rt("ls", "--config", str(cfg), "--json"),
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert ls.returncode == 0, ls.stderr
        rows = {r["name"]: r for r in json.loads(ls.stdout)}
        assert set(rows) == {"echo", "caller"}
        assert rows["echo"]["group"] == "servers" and rows["echo"]["pid"] > 0
        table = subprocess.run(
            moka_rt("ls", "--config", str(cfg)), capture_output=True, text=True, timeout=30
        )
        assert "servers" in table.stdout and "clients" in table.stdout
        echo = subprocess.run(
            moka_rt("echo", "toy/beat", "--config", str(cfg), "--count", "3"),
            capture_output=True,
            text=True,
            timeout=30,
        )
        lines = [json.loads(line) for line in echo.stdout.splitlines()]
        assert len(lines) == 3 and all("seq" in line["msg"] for line in lines)


REMOTE = """
[runtime]
namespace = "{ns}"
listen = ["tcp/127.0.0.1:{port}"]
lease_ms = 1000
job = "caller"
startup_timeout_s = {timeout}

[groups.local]
actors = ["caller"]
classes = {{ caller = "tests.toy_actors:Caller" }}

[groups.far]
actors = ["echo"]
remote = true
classes = {{ echo = "tests.toy_actors:Echo" }}
"""


def test_remote_group_is_filled_in_by_attach(tmp_path):
    port = free_port()
    cfg = write_config(tmp_path / "r.toml", REMOTE.format(ns=f"a{port}", port=port, timeout=30))
    with spawn(moka_rt("run", str(cfg))) as launcher:
        time.sleep(1.0)
        assert launcher.poll() is None, "run must wait for the remote group"
        with spawn(
            moka_rt("attach", str(cfg), "--group", "far", "--connect", f"tcp/127.0.0.1:{port}")
        ) as attached:
            launcher.wait(timeout=60)
            output = launcher.stdout.read()
            assert launcher.returncode == 0, output
            assert "waiting for remote group 'far'" in output and "moka-rt attach" in output
            assert "call 1: echo:hi1" in output
            attached.send_signal(signal.SIGTERM)
            attached.wait(timeout=15)
            assert attached.returncode == 0


def test_missing_remote_group_times_out_naming_what_is_missing(tmp_path):
    port = free_port()
    cfg = write_config(tmp_path / "r.toml", REMOTE.format(ns=f"m{port}", port=port, timeout=3))
    started = time.monotonic()
    run = subprocess.run(
        moka_rt("run", str(cfg)), capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert run.returncode == 1
    assert time.monotonic() - started < 20
    assert "actors not running after 3 s: echo (group far)" in run.stdout
