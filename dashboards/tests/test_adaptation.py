"""The adaptation kind from Python: examples/query_adaptation.py against a finished
`adaptation-quick`, and `prehend-dash report`'s view of the rounds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from prehend_dash.report_view import figures, report_png, tables

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "query_adaptation.py"


def test_adaptation_example_and_rounds_view(system, workers, tmp_path):
    c = system.client
    id = c.submit("adaptation-quick")["id"]
    workers("w-ad0", "w-ad1")
    assert c.wait(id, timeout=600)["state"] == "done"

    r = subprocess.run(
        [sys.executable, str(EXAMPLE), "--connect", system.endpoint, "--id", id],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "gmm/small-can/omega0/1" in r.stdout, r.stdout
    assert "θ̂ = [" in r.stdout and "after projection" in r.stdout, r.stdout
    assert "bad query refused (bad_request)" in r.stdout and "pressures" in r.stdout, r.stdout

    doc = c.report(id)
    panels = [p["title"] for f in figures(doc) for p in f["panels"]]
    assert panels[:3] == ["Range of motion by round", "Time in force closure", "Contact error"], panels
    assert tables(doc)[0]["header"][1:] == ["omega0", "omega1-corrected", "omega1", "omega2-corrected", "omega2"]
    out = report_png(c, id, tmp_path / "rounds.png")
    assert out.stat().st_size > 10_000
