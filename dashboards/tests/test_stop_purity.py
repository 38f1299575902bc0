"""scripts/haptic-stop-purity.py on a results file whose answer is counted by hand."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "haptic-stop-purity.py"


def stop(pattern, probes, score):
    """A decision in (t12, pattern) after `probes` more probes, and its reported stop value."""
    state = {"controller": "t12", "pattern": pattern}
    return [
        {"state": state, "action": 3, "reward": 0.0, "probes": probes, "next": state, "next_allowed": 31},
        {"state": state, "action": 4, "reward": score, "probes": 0, "next": None, "next_allowed": 0},
    ]


def episode(phase, family, transitions, shake=None):
    return {"phase": phase, "outcome": {"haptic": {"family": family, "transitions": transitions, "shake": shake}}}


def run(items, *args):
    out = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        input=json.dumps(items),
        capture_output=True,
        text=True,
    )
    return out


def test_counts_pure_states_and_early_stops(tmp_path):
    # Learning: state [1] scores above 0.7 in 5 of 5 stops (pure), state [2] in 1 of 5 (not).
    learning = [episode("learning", "cylinder", stop([1], 2, 0.9)) for _ in range(5)]
    learning += [episode("learning", "tri-prism", stop([2], 2, 0.9 if i == 0 else 0.2)) for i in range(5)]
    # Test tri-prisms: one passes [1] at probe 3, one reaches a good stop in [2] at probe 2,
    # one reaches [1] only at probe 6, one never stops well. A lift/shake rerun is ignored.
    test = [
        episode("test", "tri-prism", stop([1], 3, 0.8)),
        episode("test", "tri-prism", stop([2], 2, 0.75)),
        episode("test", "tri-prism", stop([2], 2, 0.1) + stop([1], 4, 0.9)),
        episode("test", "tri-prism", stop([2], 1, 0.3)),
        episode("test", "tri-prism", stop([1], 1, 0.9), shake={"success": True}),
    ]
    out = run(learning + test)
    assert out.returncode == 0, out.stderr
    assert "1 of 2 states are pure" in out.stdout
    row = next(l for l in out.stdout.splitlines() if l.startswith("test") and "tri-prism" in l)
    # Good stop within 4 probes: episodes 1 and 2 (episode 3's good stop comes at probe 6).
    # Pure state within 4 probes: episode 1 only.
    assert row.split()[2:] == ["4", "50%", "(", "4)", "25%", "(", "4)"], row


def test_refuses_results_without_haptic_episodes():
    out = run([{"phase": "trials", "outcome": {"smoke": {}}}])
    assert out.returncode != 0
    assert "no haptic learning episodes" in out.stderr
