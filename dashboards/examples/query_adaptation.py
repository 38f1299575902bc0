#!/usr/bin/env python3
"""Notebook-style example: the mixtures and the GMR policy of a grasp-adaptation experiment.

    python3 dashboards/examples/query_adaptation.py [--connect tcp/127.0.0.1:7447] [--id ID]

Run it against `prehend up --experiment adaptation-quick --serve`. Each `# %%` cell can be
pasted into a notebook.
"""

# %% Connect
import argparse
import json
import sys

import prehend_client
from prehend_client import PrehendError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
ap.add_argument("--id", default=None, help="experiment id (default: the latest adaptation experiment)")
args = ap.parse_args()
try:
    client = prehend_client.connect(args.connect)
except PrehendError as e:
    sys.exit(f"cannot connect: {e.message}")

# %% Pick the experiment
exps = [e for e in client.experiments() if e["kind"] == "adaptation"]
if args.id:
    exps = [e for e in exps if e["id"] == args.id]
if not exps:
    sys.exit("no adaptation experiment: run `prehend submit adaptation-quick` first")
exp = exps[-1]
id = exp["id"]
print(f"experiment {id}: {exp['state']}, {exp['done']}/{exp['total']} items")

# %% Every mixture, with its lineage
index = client.model(id, "gmm")["value"]
for m in index:
    print(f"  {m['path']:40s} K = {m['k']}  BIC {m['bic']:10.1f}  {m['samples']} samples  parent {m['parent']}")
if not index:
    sys.exit("no mixture fitted yet")

# %% One mixture as JSON: weights, means, covariances (19 × 19, row-major)
path = index[-1]["path"]
mix = client.model(id, path)["value"]
weights = mix["mixture"]["weights"]
print(f"{path}: {len(weights)} components, weights {[round(w, 3) for w in weights]}")

# %% Ask the policy at the first component's own pressures and normals
mean = mix["mixture"]["means"][0]
obj = mix["lineage"]["object"]
query = {"object": obj, "s": mean[7:10], "zeta": mean[10:19]}
if not mix["lineage"].get("reused_from"):
    query["round"] = path.split("/")[2]
answer = client.policy(id, "adaptation", query)
print(f"θ̂ = {[round(v, 3) for v in answer['theta']]} rad, ŝ = {[round(v, 2) for v in answer['s']]}")
print(f"membership {answer['membership']:.3f} → {answer['projected_membership']:.3f} after projection, λ = {answer['lambda']}")

# %% A bad query gets an error reply, not a crash
try:
    client.policy(id, "adaptation", {"object": obj, "s": [1.0], "zeta": mean[10:19]})
except PrehendError as e:
    print(f"bad query refused ({e.code}): {e.message}")
client.close()
