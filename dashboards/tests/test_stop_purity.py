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


def traced(phase, family, stops):
    """A one-segment t12 episode with a stop decision at each (probes, epsilon, score)."""
    transitions, trace, probes = [], [], 0
    for at, eps, score in stops:
        transitions += stop([7], at - probes, score)
        probes = at
        trace.append({"controller": 0, "probe": at, "epsilon": eps, "epsilon_dot": -0.1, "converged": False})
    return {
        "phase": phase,
        "outcome": {
            "haptic": {
                "family": family,
                "segments": [{"controller": "t12", "probes": probes, "converged": False}],
                "trace": trace,
                "transitions": transitions,
                "shake": None,
            }
        },
    }


def test_eps_states_split_one_pattern_by_decade():
    # One pattern throughout, but ε in [0.01, 0.1) always scores well and ε in [1, 10) never.
    learning = [traced("learning", "tri-prism", [(2, 0.05, 0.9), (3, 2.0, 0.1)]) for _ in range(5)]
    test = [
        traced("test", "tri-prism", [(2, 3.0, 0.2), (4, 0.03, 0.95)]),  # low decade at probe 4
        traced("test", "tri-prism", [(2, 3.0, 0.2), (5, 0.03, 0.95)]),  # only at probe 5
    ]
    by_pattern = run(learning + test)
    by_eps = run(learning + test, "--state", "eps")
    assert by_pattern.returncode == 0 and by_eps.returncode == 0, by_pattern.stderr + by_eps.stderr

    def tri_test_row(out):
        row = next(l for l in out.stdout.splitlines() if l.startswith("test") and "tri-prism" in l)
        return row.split()[2:]

    # The pattern mixes 5 good and 5 bad stops: not pure. By decade, (t12, -2) is pure.
    assert "0 of 1 states are pure" in by_pattern.stdout
    assert tri_test_row(by_pattern) == ["2", "50%", "(", "4)", "0%", "(", "4)"]
    assert "1 of 2 states are pure" in by_eps.stdout
    assert tri_test_row(by_eps) == ["2", "50%", "(", "4)", "50%", "(", "4)"]


def test_refuses_input_that_is_not_json():
    out = subprocess.run([sys.executable, str(SCRIPT)], input="", capture_output=True, text=True)
    assert out.returncode != 0
    assert "cannot read the results JSON" in out.stderr
