"""The rerun converter of reactive-reach timelines (prehend_dash.reach_rrd): a small timeline in
the documented format becomes a recording that rerun's own reader verifies and that holds the
scene's entities; a file of another format is refused with a clear error."""

import json
import subprocess
import sys

import pytest

SCRIPT = [sys.executable, "-m", "prehend_dash.reach_rrd"]


def pose(x, y, z):
    return {"position": [x, y, z], "rotation": [0.0, 0.0, 0.0, 1.0]}


def timeline():
    frames = []
    for k in range(5):
        t = 0.02 * k
        frames.append(
            {
                "t": t,
                "stage": "reach" if k < 3 else "close",
                "palm": pose(-0.3 + 0.05 * k, 0.0, 0.15),
                "object": pose(0.0, 0.0, 0.125),
                "clutter": [pose(-0.2, 0.1, 0.05)],
                "tips": [[-0.25 + 0.05 * k, 0.02 * f, 0.15] for f in range(3)],
                "joints": [0.1 * k] * 4,
                "contacts": [{"point": [-0.2, 0.08, 0.1], "impulse": 0.01}] if k == 2 else [],
                "setpoint": {
                    "phase": 1.0 - 0.2 * k,
                    "palm": pose(-0.3 + 0.05 * k, 0.0, 0.15),
                    "apertures": [0.2, 0.3, 0.4],
                    "reach_push": [0.0, 0.5, 0.0],
                    "finger_push": [0.0, 0.1, 0.0],
                }
                if k < 3
                else None,
            }
        )
    return {
        "format": "prehend-reach-timeline/1",
        "object_shape": {"shape": "cylinder", "radius": 0.035, "half_height": 0.125},
        "clutter_shapes": [{"shape": "box", "half_extents": [0.02, 0.02, 0.05]}],
        "object_ecvds": [{"position": [0.035, 0.0, 0.1], "direction": [0.0, 0.0, 1.0]}],
        "obstacle_ecvds": [{"position": [-0.18, 0.1, 0.1], "direction": [0.0, 0.0, 1.0]}],
        "frames": frames,
    }


def test_a_timeline_becomes_a_recording_rerun_reads(tmp_path):
    src, out = tmp_path / "timeline.json", tmp_path / "reach.rrd"
    src.write_text(json.dumps(timeline()))
    subprocess.run([*SCRIPT, str(src), str(out)], check=True)
    subprocess.run(["rerun", "rrd", "verify", str(out)], check=True, capture_output=True)
    printed = subprocess.run(
        ["rerun", "rrd", "print", str(out)], check=True, capture_output=True, text=True
    ).stdout
    for entity in ["/world/object/shape", "/world/clutter/0", "/world/contacts",
                   "/world/fields/reach_push", "/dmp/aperture/2", "/fields/finger_push/1"]:
        assert entity in printed, entity


@pytest.mark.parametrize(
    "content, needle",
    [("{\"format\": \"something-else/9\"}", "is not a prehend-reach-timeline/1"),
     ("not json", "cannot read the timeline")],
)
def test_other_files_are_refused(tmp_path, content, needle):
    src = tmp_path / "timeline.json"
    src.write_text(content)
    run = subprocess.run([*SCRIPT, str(src), str(tmp_path / "x.rrd")], capture_output=True, text=True)
    assert run.returncode == 2
    assert needle in run.stderr
