"""Two hosts on one machine for tests: two network namespaces joined by a veth pair.

:func:`two_hosts` creates namespaces ``A`` and ``B`` (names and a /24 unique to the test run),
each with ``lo`` up and one end of the veth pair addressed ``.1`` (A) and ``.2`` (B); it deletes
them on exit, after killing every process still inside them, even when the test failed.
:class:`Host` starts processes in its namespace in their own process group (killed at exit) and
cuts or restores its end of the link. Needs root and ``ip`` (iproute2).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

IP = shutil.which("ip") or "/usr/sbin/ip"
STOP_GRACE_S = 5.0
_counter = itertools.count()


class NetnsError(RuntimeError):
    """An ``ip`` command failed: the message has the command and what it printed."""


def ip(*args: str) -> str:
    """Run ``ip ARGS`` and return its output; raise :class:`NetnsError` when it fails."""
    done = subprocess.run([IP, *args], capture_output=True, text=True, timeout=10)
    if done.returncode != 0:
        raise NetnsError(f"`ip {' '.join(args)}` failed ({done.returncode}): {done.stderr.strip()}")
    return done.stdout


@dataclass
class Host:
    """One network namespace with one end of the link."""

    netns: str
    veth: str
    address: str
    processes: list[subprocess.Popen[str]] = field(default_factory=list)

    def argv(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host's namespace (``ip netns exec`` execs it: same pid)."""
        return [IP, "netns", "exec", self.netns, *argv]

    def start(
        self, argv: list[str], *, cwd: Path, env: dict[str, str], log: Path
    ) -> subprocess.Popen[str]:
        """Start ``argv`` here in its own session, stdout and stderr into ``log``."""
        with open(log, "w") as out:
            proc = subprocess.Popen(
                self.argv(argv),
                cwd=cwd,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                text=True,
            )
        self.processes.append(proc)
        return proc

    def pids(self) -> list[int]:
        """Every process inside this namespace."""
        return [int(p) for p in ip("netns", "pids", self.netns).split()]

    def link_down(self) -> None:
        ip("-n", self.netns, "link", "set", self.veth, "down")

    def link_up(self) -> None:
        ip("-n", self.netns, "link", "set", self.veth, "up")

    def stop_all(self) -> None:
        """SIGTERM each started process group, SIGKILL what is left after a grace period,
        then SIGKILL anything else still in the namespace (children in their own sessions)."""
        for proc in self.processes:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in self.processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        with contextlib.suppress(NetnsError):
            for pid in self.pids():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


def _unique() -> tuple[str, int]:
    """A name stem and a subnet number (10.<200-254>.<0-255>.0/24) unique to this run."""
    n = next(_counter)
    stem = f"mk{os.getpid() % 100000}{n}"
    third = (os.getpid() + n) % 256
    second = 200 + (os.getpid() // 256 + n) % 55
    return stem, second * 256 + third


@contextlib.contextmanager
def two_hosts() -> Iterator[tuple[Host, Host]]:
    """Hosts A and B linked by a veth pair; everything is removed on exit."""
    stem, subnet = _unique()
    prefix = f"10.{subnet // 256}.{subnet % 256}"
    a = Host(f"{stem}a", f"{stem}va", f"{prefix}.1")
    b = Host(f"{stem}b", f"{stem}vb", f"{prefix}.2")
    created: list[Host] = []
    try:
        for host in (a, b):
            ip("netns", "add", host.netns)
            created.append(host)
            ip("-n", host.netns, "link", "set", "lo", "up")
        ip("link", "add", a.veth, "type", "veth", "peer", "name", b.veth)
        for host in (a, b):
            ip("link", "set", host.veth, "netns", host.netns)
            ip("-n", host.netns, "addr", "add", f"{host.address}/24", "dev", host.veth)
            ip("-n", host.netns, "link", "set", host.veth, "up")
        yield a, b
    finally:
        for host in created:
            host.stop_all()
        for host in created:
            with contextlib.suppress(NetnsError):
                ip("netns", "delete", host.netns)
        # A veth pair still in the root namespace (setup failed half way) goes with one end.
        with contextlib.suppress(NetnsError):
            ip("link", "delete", a.veth)
