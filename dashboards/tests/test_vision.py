"""The vision kind from Python: examples/query_aspect.py and query_orientation.py send rendered
PNGs from disk."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "query_aspect.py"
ORIENTATION = Path(__file__).resolve().parents[1] / "examples" / "query_orientation.py"


def test_aspect_example_sends_a_png_and_reports_refusals(system, workers, tmp_path):
    c = system.client
    id = c.submit("vision-quick")["id"]
    workers("w-vision")
    assert c.wait(id, timeout=300)["state"] == "done"
    png = tmp_path / "cup.png"
    made = subprocess.run(
        [str(system.bin), "aspect-image", "--object", "cup", "--aspect", "0.3,0.2,0.9", "--size", "96", "--out", str(png)],
        capture_output=True, text=True, timeout=60,
    )
    assert made.returncode == 0, made.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run(
        [sys.executable, str(EXAMPLE), str(png), "--object", "cup", "--truth", "0.3,0.2,0.9",
         "--connect", system.endpoint, "--id", id],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert re.search(rf"experiment {id}: constellations per object \{{'cup': \d+, 'mug': \d+\}}", out), out
    assert re.search(r"\d+ of \d+ constellations observed; \d+ estimate\(s\), best", out) or \
        "no learned constellation is observed" in out, out
    assert "bad image refused (bad_request): not a PNG image" in out, out

    # Part (a): a prism image from disk to the orientation policy.
    prism = tmp_path / "prism.png"
    made = subprocess.run(
        [str(system.bin), "prism-image", "--family", "tri-prism", "--seed", "4242", "--size", "64", "--out", str(prism)],
        capture_output=True, text=True, timeout=60,
    )
    assert made.returncode == 0, made.stderr
    r = subprocess.run(
        [sys.executable, str(ORIENTATION), str(prism), "--connect", system.endpoint, "--id", id],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert re.search(rf"experiment {id}: features per grasp type \(two-finger, three-finger\) \[\d+, \d+\], images 64 px", out), out
    assert re.search(r"grasp: (two|three)-finger at wrist yaw -?\d+\.\d°", out) or \
        "no learned feature responds" in out, out
    assert "bad image refused (bad_request): a 64 × 64 image has 4096 pixels; 'pixels' holds 1" in out, out
