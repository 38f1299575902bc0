"""The Python client on the secured deployment of deploy/secure/: a real zenohd router with
mutual TLS and per-role access control, a coordinator and a worker holding their role
certificates, and `prehend_client` connecting with the client role's json5 file. A Python
session holding the worker certificate is denied the client's keys."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

import prehend_client
from conftest import REPO, Proc, free_port, prehend_bin


def zenohd() -> str:
    for c in [os.environ.get("ZENOHD"), shutil.which("zenohd"), str(Path.home() / ".cargo/bin/zenohd")]:
        if c and Path(c).is_file():
            return c
    pytest.fail("zenohd is not installed: scripts/test installs it (cargo install zenohd)", pytrace=False)


def wait_listening(port: int, timeout: float = 20) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    pytest.fail(f"zenohd never listened on {port}", pytrace=False)


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("secure")
    tls = tmp / "tls"
    subprocess.run(["bash", str(REPO / "deploy/secure/make-test-ca.sh"), str(tls)], check=True, capture_output=True)
    port = free_port()
    ep = f"tls/localhost:{port}"
    procs = [Proc("zenohd", [zenohd(), "--config", str(tls / "zenohd.json5"), "--listen", ep], tmp)]
    wait_listening(port)
    bin = str(prehend_bin())
    procs.append(
        Proc(
            "coordinator",
            [bin, "coordinator", "--store", str(tmp / "store"), "--zenoh-config", str(tls / "coordinator.json5"), "--connect", ep],
            tmp,
        )
    )
    procs.append(
        Proc(
            "worker",
            [bin, "worker", "--zenoh-config", str(tls / "worker.json5"), "--connect", ep, "--name", "pw", "--threads", "1"],
            tmp,
        )
    )
    yield ep, tls, procs
    for p in reversed(procs):
        p.stop()


def test_client_role_submits_and_reads_over_tls(secured):
    ep, tls, procs = secured
    deadline = time.monotonic() + 30
    client = prehend_client.connect(ep, config=tls / "client.json5", timeout=3)
    while True:
        try:
            client.experiments()
            break
        except prehend_client.PrehendError:
            if time.monotonic() > deadline:
                pytest.fail("coordinator never answered:\n" + "\n".join(p.log()[-2000:] for p in procs), pytrace=False)
            time.sleep(0.3)
    st = client.submit({"name": "py-secure", "kind": "smoke", "seed": 5, "trials": 12})
    final = client.wait(st["id"], timeout=120)
    assert final["state"] == "done" and final["done"] == 12, final
    results = client.results(st["id"])
    assert len(results) == 12 and all(r["worker"] == "pw" for r in results)
    assert client.workers() == ["pw"]
    client.close()


def test_worker_certificate_cannot_use_client_keys(secured):
    ep, tls, _ = secured
    impostor = prehend_client.connect(ep, config=str(tls / "worker.json5"), timeout=1.5)
    with pytest.raises(prehend_client.NoReply):
        impostor.experiments()
    with pytest.raises(prehend_client.NoReply):
        impostor.submit({"name": "nope", "kind": "smoke", "seed": 1, "trials": 3})
    impostor.close()


def test_no_certificate_is_refused(secured):
    ep, tls, _ = secured
    text = (tls / "client.json5").read_text()
    anonymous = tls / "anonymous.json5"
    anonymous.write_text(
        "\n".join(
            l for l in text.splitlines()
            if not any(k in l for k in ("connect_private_key", "connect_certificate", "enable_mtls"))
        )
    )
    with pytest.raises(prehend_client.ConnectError):
        c = prehend_client.connect(ep, config=anonymous, timeout=1.5)
        c.experiments()
