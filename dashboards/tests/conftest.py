"""Real processes for the tests: a `prehend coordinator` and `prehend worker`s from the built
binary, on a free loopback port, with a temporary store. Nothing is mocked."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Optional

import pytest

import prehend_client

REPO = Path(__file__).resolve().parents[2]


def prehend_bin() -> Path:
    env = os.environ.get("PREHEND_BIN")
    candidates = [Path(env)] if env else [REPO / "target/release/prehend", REPO / "target/debug/prehend"]
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    pytest.fail(
        "no prehend binary: looked at "
        + ", ".join(str(c) for c in candidates)
        + "; build it with `cargo build -p prehend` (or set PREHEND_BIN)",
        pytrace=False,
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A child process with its output in a log file; stopped by its own pid only."""

    def __init__(self, name: str, argv: List[str], logdir: Path, env: Optional[dict] = None):
        self.name = name
        self.log_path = logdir / f"{name}.log"
        self._log = open(self.log_path, "wb")
        self.p = subprocess.Popen(
            argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env
        )

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.p.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self._log.close()


def dash_command() -> List[str]:
    """The installed `prehend-dash` console script of this Python (not another one on PATH)."""
    exe = Path(sys.executable).parent / "prehend-dash"
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "prehend_dash.cli"]


def start_dash(endpoint: str, port: int, logdir: Path) -> Proc:
    """`prehend-dash live` as a real process (the installed console script)."""
    argv = dash_command()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return Proc(f"dash-{port}", argv + ["live", "--connect", endpoint, "--port", str(port)], logdir, env)


class System:
    def __init__(self, tmp: Path, port: Optional[int] = None):
        self.bin = prehend_bin()
        self.tmp = tmp
        self.port = port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.procs: List[Proc] = []
        self.coordinator = self._spawn(
            "coordinator",
            [str(self.bin), "coordinator", "--store", str(tmp / "store"), "--listen", self.endpoint],
        )
        self.client = self._wait_ready()

    def _spawn(self, name: str, argv: List[str], env: Optional[dict] = None) -> Proc:
        p = Proc(name, argv, self.tmp, env)
        self.procs.append(p)
        return p

    def _wait_ready(self) -> prehend_client.Client:
        deadline = time.monotonic() + 30
        last = None
        while time.monotonic() < deadline:
            if not self.coordinator.alive():
                pytest.fail(f"coordinator exited:\n{self.coordinator.log()}", pytrace=False)
            try:
                c = prehend_client.connect(self.endpoint, timeout=3)
            except prehend_client.ConnectError as e:
                last = e
                time.sleep(0.2)
                continue
            try:
                c.experiments()
                return c
            except prehend_client.PrehendError as e:
                last = e
                c.close()
                time.sleep(0.2)
        pytest.fail(f"coordinator not ready on {self.endpoint}: {last}\n{self.coordinator.log()}", pytrace=False)

    def worker(self, name: str, threads: int = 1, throttle_ms: int = 0) -> Proc:
        return self._spawn(
            name,
            [
                str(self.bin), "worker", "--connect", self.endpoint, "--threads", str(threads),
                "--name", name, "--throttle-ms", str(throttle_ms),
            ],
        )

    def dash(self, port: int) -> Proc:
        p = start_dash(self.endpoint, port, self.tmp)
        self.procs.append(p)
        return p

    def wait_workers(self, names: List[str], timeout: float = 20) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if set(names) <= set(self.client.workers()):
                return
            time.sleep(0.2)
        pytest.fail(f"workers {names} never showed liveliness tokens; seen {self.client.workers()}", pytrace=False)

    def stop_all(self) -> None:
        self.client.close()
        for p in reversed(self.procs):
            p.stop()


@pytest.fixture(scope="session")
def system(tmp_path_factory):
    s = System(tmp_path_factory.mktemp("prehend"))
    yield s
    s.stop_all()


@pytest.fixture
def workers(system):
    """Starts named workers for one test and stops them after it."""
    started: List[Proc] = []

    def start(*names: str, threads: int = 1, throttle_ms: int = 0) -> List[Proc]:
        ps = [system.worker(n, threads=threads, throttle_ms=throttle_ms) for n in names]
        started.extend(ps)
        system.wait_workers(list(names))
        return ps

    yield start
    for p in started:
        p.stop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call" and rep.failed:
        s = item.funcargs.get("system")
        if isinstance(s, System):
            for p in s.procs:
                tail = p.log()[-3000:]
                rep.sections.append((f"log of {p.name}", tail))
