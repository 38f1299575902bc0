#!/usr/bin/env python3
"""Notebook-style example: the motor primitives and the `reach` policy of a reactive experiment.

    python3 dashboards/examples/query_reach.py [--connect tcp/127.0.0.1:7447] [--id ID]

Run it against `prehend up --experiment reactive-quick --serve`. Each `# %%` cell can be pasted
into a notebook.
"""

# %% Connect
import argparse
import math
import sys

import prehend_client
from prehend_client import PrehendError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
ap.add_argument("--id", default=None, help="experiment id (default: the latest reactive experiment)")
args = ap.parse_args()
try:
    client = prehend_client.connect(args.connect)
except PrehendError as e:
    sys.exit(f"cannot connect: {e.message}")

# %% Pick the experiment
exps = [e for e in client.experiments() if e["kind"] == "reactive"]
if args.id:
    exps = [e for e in exps if e["id"] == args.id]
if not exps:
    sys.exit("no reactive experiment: run `prehend submit reactive-quick` first")
exp = exps[-1]
id = exp["id"]
print(f"experiment {id}: {exp['state']}, {exp['done']}/{exp['total']} items")

# %% The stored model: two DMPs on one phase, the fields, the hand's table
model = client.model(id, "reach")["value"]
transport, preshape = model["model"]["transport"], model["model"]["preshape"]
print(f"transport: {len(transport['weights'])} DoF × {len(transport['basis']['centers'])} basis functions, tau {transport['tau']} s")
print(f"preshape: {len(preshape['weights'])} fingers, apertures {preshape['demo_start'][0]:.2f} -> {preshape['demo_goal'][0]:.2f} rad")

# %% Plan a reach with no descriptors: the motor primitives alone
reach = {"start": [-0.35, 0.04, 0.22], "goal": [-0.09, 0.0, 0.15], "approach": [1, 0, -0.25]}
bare = client.policy(id, "reach", reach)
print(f"{len(bare['t'])} set-points; fields {bare['fields']}: {bare['note']}")
end = bare["palm_position"][-1]
print(f"ends {math.dist(end, reach['goal']) * 1000:.1f} mm from the goal")

# %% An obstacle edge beside the way in: the reaching field pushes the hand off the bare path
edge = {"position": [-0.22, -0.05, 0.18], "direction": [0, 0, 1]}
pushed = client.policy(id, "reach", {**reach, "obstacles": [edge]})
apart = max(math.dist(a, b) for a, b in zip(bare["palm_position"], pushed["palm_position"]))
print(f"fields {pushed['fields']}: the path moves up to {apart * 1000:.1f} mm away from the edge's side")

# %% The object's outline (a cylinder's edges ahead of the goal): each finger's preshape goal
# comes from the contact plane near it
axis = [-0.09 + 0.07, 0.0, 0.15 - 0.0175]
outline = [
    {"position": [axis[0] + 0.035 * math.cos(a), axis[1] + 0.035 * math.sin(a), axis[2] + 0.01 * h],
     "direction": [0, 0, 1]}
    for a in [2 * math.pi * k / 24 for k in range(24)]
    for h in range(-5, 6)
]
wrapped = client.policy(id, "reach", {**reach, "object": outline})
goals = ", ".join(f"{g:.2f} ({s})" for g, s in zip(wrapped["finger_goals"], wrapped["finger_goal_sources"]))
print(f"finger goals: {goals}")

# %% A bad query gets an error reply, not a crash
try:
    client.policy(id, "reach", {**reach, "approach": [0, 0, 0]})
except PrehendError as e:
    print(f"bad query refused ({e.code}): {e.message}")
client.close()
