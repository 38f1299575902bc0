"""The reactive kind from Python: examples/query_reach.py against a finished `reactive-quick`."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "query_reach.py"


def test_reach_example_plans_reaches_and_reports_refusals(system, workers):
    c = system.client
    id = c.submit("reactive-quick")["id"]
    workers("w-reach")
    assert c.wait(id, timeout=300)["state"] == "done"
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--connect", system.endpoint, "--id", id],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert f"experiment {id}: done, 31/31 items" in out, out
    assert "transport: 3 DoF × 30 basis functions" in out, out
    assert "fields none: no descriptors were given" in out, out
    mm = float(re.search(r"ends ([0-9.]+) mm from the goal", out).group(1))
    assert mm < 10.0, out
    moved = float(re.search(r"fields active: the path moves up to ([0-9.]+) mm", out).group(1))
    assert moved > 2.0, out
    goals = re.search(r"finger goals: (.*)", out).group(1)
    assert goals.count("(contact-plane)") == 3, out
    assert "bad query refused (bad_request)" in out and "approach has zero length" in out, out
