#!/usr/bin/env python3
"""Notebook-style example: connect, pick the latest finished experiment, query its policy.

    python3 dashboards/examples/query_policy.py [--connect tcp/127.0.0.1:7447] [--policy NAME]
                                                [--query '{"state": [...]}']

Run it against `prehend up --serve`. Each `# %%` cell can be pasted into a notebook.
"""

# %% Connect
import argparse
import json
import sys

import prehend_client
from prehend_client import NotFound, PrehendError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
ap.add_argument("--policy", default=None, help="policy name (default: the experiment's kind, e.g. haptic)")
ap.add_argument("--query", default="{}", help="the policy query, as JSON")
args = ap.parse_args()

try:
    client = prehend_client.connect(args.connect)
except PrehendError as e:
    sys.exit(f"cannot connect: {e.message}")

# %% Pick the latest finished experiment
try:
    experiments = client.experiments()
except PrehendError as e:
    sys.exit(str(e))
done = [e for e in experiments if e["state"] == "done"]
if not done:
    sys.exit("no finished experiment yet: run `prehend submit smoke` and wait for it")


def order(e):
    tail = e["id"].rsplit("-", 1)[-1]
    return int(tail) if tail.isdigit() else -1


latest = max(done, key=order)
print(f"latest finished experiment: {latest['id']} ({latest['kind']}, {latest['done']} trials)")
print("scores:", json.dumps(latest["scores"], indent=None))

# %% What does it serve?
models = client.models(latest["id"])
print("models:", models or "none")
policies = client.policies(latest["id"])
print("policies:", policies or "none")
# A wrong name gets a not_found reply that lists the served ones.
policy = args.policy or (policies[0] if policies else latest["kind"])

# %% Ask the policy
query = json.loads(args.query)
try:
    answer = client.policy(latest["id"], policy, query)
except NotFound as e:
    # Smoke and null experiments learn nothing, so they serve no policy: say so, plainly.
    print(f"no policy served: {e.message}")
    sys.exit(0)
except PrehendError as e:
    sys.exit(f"the policy refused the query ({e.code}): {e.message}")
print(f"policy {policy} answered {json.dumps(query)} with:")
print(json.dumps(answer, indent=2))

# %% A model snapshot, when there is one
if models:
    snap = client.model(latest["id"], models[0])
    print(f"model {snap['model']} v{snap['version']} at log position {snap['log_position']}:")
    print(json.dumps(snap.get("value"))[:600])
client.close()
