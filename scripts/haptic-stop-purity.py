#!/usr/bin/env python3
"""How well do the haptic policy's states tell a good early stop from a bad one?

Reads `prehend results ID --json` of a finished `haptic` experiment (stdin or a file). Every
decision of a learning or test episode where the policy could have stopped but did not reports
what stopping would have scored (a terminal transition with no next state). A state is *pure*
when at least `--min-visits` such decisions were seen in it during learning (all object
families pooled, as the policy cannot tell them apart) and at least `--purity` of them scored
above 0.7. Per family, this prints the share of episodes that

  * had a stop above 0.7 at some decision within `--probes` probes, and
  * passed through a pure state within `--probes` probes.

The second share bounds how many episodes a policy that keeps ≥ `--purity` of its stops above
0.7 can stop within that many probes, whatever it learns. docs/haptic.md quotes its output.

`--state` asks the same of other state definitions, computed from the episode's trace at each
decision: `policy` (the state as the policy saw it, with its ε band when it had one, the
default), `pattern` (controller and membership pattern, the paper's state), `eps`
(controller and log10 ε in `--bins` bins per decade), `pattern+eps` (both), and `score` (what
stopping would score, in bins of 0.05: perfect information, an upper bound).

    prehend results haptic-full-1 --json | scripts/haptic-stop-purity.py
    scripts/haptic-stop-purity.py results.json --state pattern+eps --bins 2
"""
import argparse
import collections
import json
import math
import sys

TERMINATE = 4
FAMILIES = ["cylinder", "rect-prism", "tri-prism"]


def state_key(kind, bins, state, point, score):
    """The decision's state under definition `kind`; `point` is its trace point (or None)."""
    pattern = (state["controller"], tuple(state["pattern"]))
    if kind == "policy":
        return pattern + (state.get("band"),)
    if kind == "pattern":
        return pattern
    if kind == "score":
        return (state["controller"], math.floor(score * 20))
    if point is None:
        return None
    band = math.floor(bins * math.log10(max(point["epsilon"], 1e-12)))
    return (state["controller"], band) if kind == "eps" else pattern + (band,)


def stop_decisions(episode, kind="policy", bins=1):
    """(probes so far, state, stop score) at each decision that reported a stop value."""
    # A segment's first point shares its probe count with the previous segment's last one: key
    # the points by (controller, probes), the last one winning.
    segments = episode.get("segments", [])
    trace = {
        (segments[p["controller"]]["controller"], p["probe"]): p
        for p in episode.get("trace", [])
        if p["controller"] < len(segments)
    }
    probes, out = 0, []
    for t in episode["transitions"]:
        probes += t["probes"]
        s = t["state"]
        if t["action"] == TERMINATE and t["next"] is None and s["controller"] is not None:
            key = state_key(kind, bins, s, trace.get((s["controller"], probes)), t["reward"])
            if key is not None:
                out.append((probes, key, t["reward"]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", help="results JSON (default: stdin)")
    ap.add_argument("--probes", type=int, default=4)
    ap.add_argument("--purity", type=float, default=0.93)
    ap.add_argument("--min-visits", type=int, default=5)
    ap.add_argument(
        "--state", choices=["policy", "pattern", "eps", "pattern+eps", "score"], default="policy"
    )
    ap.add_argument("--bins", type=int, default=1, help="ε bins per decade (eps states)")
    a = ap.parse_args()
    try:
        items = json.load(open(a.results) if a.results else sys.stdin)
    except (OSError, json.JSONDecodeError) as e:
        sys.exit(f"cannot read the results JSON ({e}); expected `prehend results ID --json` output")
    episodes = collections.defaultdict(list)  # phase -> [(family, decisions)]
    for x in items:
        h = (x.get("outcome") or {}).get("haptic")
        # Test episodes that took the lift/shake test are reruns of first-stage ones.
        if h and x.get("phase") in ("learning", "test") and h.get("shake") is None:
            episodes[x["phase"]].append((h["family"], stop_decisions(h, a.state, a.bins)))
    if not episodes["learning"]:
        sys.exit("no haptic learning episodes in the input (is it a haptic experiment's results?)")
    seen = collections.defaultdict(list)
    for _, decisions in episodes["learning"]:
        for _, state, score in decisions:
            seen[state].append(score > 0.7)
    pure = {
        s for s, v in seen.items() if len(v) >= a.min_visits and sum(v) / len(v) >= a.purity
    }
    print(f"{len(pure)} of {len(seen)} states are pure (≥ {a.purity:.0%} of ≥ {a.min_visits} stops > 0.7)")
    print(f"{'phase':<9} {'family':<11} {'episodes':>8} {'stop > 0.7 within':>18} {'pure state within':>18}")
    for phase in ("learning", "test"):
        for fam in FAMILIES:
            eps = [d for f, d in episodes[phase] if f == fam]
            if not eps:
                continue
            k = a.probes
            avail = sum(any(p <= k and r > 0.7 for p, _, r in d) for d in eps) / len(eps)
            hit = sum(any(p <= k and s in pure for p, s, _ in d) for d in eps) / len(eps)
            print(f"{phase:<9} {fam:<11} {len(eps):>8} {avail:>13.0%} ({k:>2}) {hit:>13.0%} ({k:>2})")


if __name__ == "__main__":
    main()
