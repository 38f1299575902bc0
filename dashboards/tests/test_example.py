"""examples/query_policy.py as a real script against a real coordinator."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "query_policy.py"


def test_query_policy_example_explains_that_no_policy_is_served(system, workers):
    c = system.client
    id = c.submit({"name": "ex", "kind": "null", "trials": 5})["id"]
    workers("w-ex")
    assert c.wait(id, timeout=60)["state"] == "done"
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--connect", system.endpoint, "--policy", "grasp"],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert f"latest finished experiment: {id}" in r.stdout, r.stdout
    # The coordinator's own message, passed through.
    assert f"no policy served: experiment '{id}' serves no policy 'grasp'; it serves: []" in r.stdout, r.stdout
    assert "policies: none" in r.stdout, r.stdout


def test_query_policy_example_without_coordinator_fails_clearly(tmp_path):
    from conftest import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    r = subprocess.run([sys.executable, str(EXAMPLE), "--connect", ep], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "cannot connect" in r.stderr and ep in r.stderr, r.stderr
