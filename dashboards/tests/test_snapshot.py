"""`prehend-dash snapshot` as a real command against a real coordinator."""

from __future__ import annotations

import subprocess

import numpy as np
from PIL import Image


def dash_cmd():
    from conftest import dash_command

    return dash_command()


def test_snapshot_png_is_written_and_not_blank(system, workers, tmp_path):
    c = system.client
    id = c.submit({"name": "snap", "kind": "smoke", "seed": 9, "trials": 30})["id"]
    workers("w-snap")
    assert c.wait(id, timeout=120)["state"] == "done"

    out = tmp_path / "curves" / "snap.png"
    r = subprocess.run(
        dash_cmd() + ["snapshot", id, "--out", str(out), "--connect", system.endpoint],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.stat().st_size > 10_000
    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    assert img.shape[0] > 300 and img.shape[1] > 600
    assert img.std() > 10, f"blank-looking image, std {img.std():.2f}"
    # Not only white and black: the curves and bars are drawn in colour.
    colourful = (img.max(axis=2) - img.min(axis=2)) > 60
    assert colourful.mean() > 0.005, f"only {colourful.mean():.4f} of pixels are coloured"


def test_snapshot_of_an_unknown_experiment_reports_the_coordinators_message(system, tmp_path):
    out = tmp_path / "none.png"
    r = subprocess.run(
        dash_cmd() + ["snapshot", "no-such-1", "--out", str(out), "--connect", system.endpoint],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode != 0
    assert "no-such-1" in r.stderr and "not_found" in r.stderr, r.stderr
    assert not out.exists()


def test_snapshot_follow_waits_for_the_end(system, workers, tmp_path):
    c = system.client
    id = c.submit({"name": "snap-follow", "kind": "smoke", "seed": 2, "trials": 40})["id"]
    out = tmp_path / "follow.png"
    p = subprocess.Popen(
        dash_cmd() + ["snapshot", id, "--follow", "--out", str(out), "--connect", system.endpoint],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # Queued, no worker: it must wait, not draw an empty figure.
        try:
            p.wait(3)
            raise AssertionError(f"snapshot --follow returned before the experiment ran: {p.communicate()}")
        except subprocess.TimeoutExpired:
            pass
        assert not out.exists()
        workers("w-follow", throttle_ms=20)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert c.status(id)["state"] == "done"
    img = np.asarray(Image.open(out).convert("RGB"), dtype=float)
    assert img.std() > 10
