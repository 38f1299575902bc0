"""The vision kind from Python: examples/query_aspect.py and query_orientation.py send rendered
PNGs from disk."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "query_aspect.py"
ORIENTATION = Path(__file__).resolve().parents[1] / "examples" / "query_orientation.py"


def run_ok(argv, timeout):
    """Runs a command; asserts it succeeded and returns its stdout."""
    r = subprocess.run([str(a) for a in argv], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_aspect_example_sends_a_png_and_reports_refusals(system, workers, tmp_path):
    c = system.client
    id = c.submit("vision-quick")["id"]
    workers("w-vision")
    assert c.wait(id, timeout=300)["state"] == "done"
    png = tmp_path / "cup.png"
    run_ok([system.bin, "aspect-image", "--object", "cup", "--aspect", "0.3,0.2,0.9", "--size", "96",
            "--out", png], timeout=60)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = run_ok([sys.executable, EXAMPLE, png, "--object", "cup", "--truth", "0.3,0.2,0.9",
                  "--connect", system.endpoint, "--id", id], timeout=120)
    assert re.search(rf"experiment {id}: constellations per object \{{'cup': \d+, 'mug': \d+\}}", out), out
    assert re.search(r"\d+ of \d+ constellations observed; \d+ estimate\(s\), best", out) or \
        "no learned constellation is observed" in out, out
    assert "bad image refused (bad_request): not a PNG image" in out, out

    # Part (a): a prism image from disk to the orientation policy.
    prism = tmp_path / "prism.png"
    run_ok([system.bin, "prism-image", "--family", "tri-prism", "--seed", "4242", "--size", "64",
            "--out", prism], timeout=60)
    out = run_ok([sys.executable, ORIENTATION, prism, "--connect", system.endpoint, "--id", id],
                 timeout=120)
    assert re.search(rf"experiment {id}: features per grasp type \(two-finger, three-finger\) \[\d+, \d+\], images 64 px", out), out
    assert re.search(r"grasp: (two|three)-finger at wrist yaw -?\d+\.\d°", out) or \
        "no learned feature responds" in out, out
    assert "bad image refused (bad_request): a 64 × 64 image has 4096 pixels; 'pixels' holds 1" in out, out
