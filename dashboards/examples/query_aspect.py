#!/usr/bin/env python3
"""Notebook-style example: ask a vision experiment's `aspect` policy which way an object faces.

    prehend aspect-image --object mug --aspect 0.6,0.3,0.5 --size 96 --out mug.png
    python3 dashboards/examples/query_aspect.py mug.png --object mug [--connect EP] [--id ID]

Run it against `prehend up --experiment vision-quick --serve` (its models are learned on
96 × 96 images; the policy takes images of the size the model was learned on). The image is sent as base64 PNG
bytes; a raw array works too ({"width", "height", "pixels": row-major intensities in [0, 1]}).
Each `# %%` cell can be pasted into a notebook.
"""

# %% Connect
import argparse
import base64
import math
import sys
from pathlib import Path

import prehend_client
from prehend_client import PrehendError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("image", type=Path, help="a PNG image of the object (prehend aspect-image writes one)")
ap.add_argument("--object", default="mug", help="cup, block, mug or spray-bottle")
ap.add_argument("--truth", default=None, help="the true aspect x,y,z, to print the plain angle to it (not modulo the object's symmetry)")
ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
ap.add_argument("--id", default=None, help="experiment id (default: the latest vision experiment)")
args = ap.parse_args()
try:
    client = prehend_client.connect(args.connect)
except PrehendError as e:
    sys.exit(f"cannot connect: {e.message}")

# %% Pick the experiment
exps = [e for e in client.experiments() if e["kind"] == "vision"]
if args.id:
    exps = [e for e in exps if e["id"] == args.id]
if not exps:
    sys.exit("no vision experiment: run `prehend submit vision-quick` first")
id = exps[-1]["id"]
model = client.model(id, "constellations")["value"]
chains = {name: len(m["chains"]) for name, m in model["objects"].items()}
print(f"experiment {id}: constellations per object {chains}")

# %% Send the image from disk
png = base64.b64encode(args.image.read_bytes()).decode("ascii")
answer = client.policy(id, "aspect", {"object": args.object, "png": png})
if not answer["covered"]:
    print(f"no learned constellation is observed in {args.image}")
else:
    best = answer["aspects"][0]
    x, y, z = best["aspect"]
    print(f"{answer['observed']} of {answer['constellations']} constellations observed; "
          f"{len(answer['aspects'])} estimate(s), best ({x:.3f}, {y:.3f}, {z:.3f}), "
          f"log density {best['log_density']:.2f}")
    if args.truth:
        t = [float(v) for v in args.truth.split(",")]
        n = math.sqrt(sum(v * v for v in t))
        cos = sum(a * b / n for a, b in zip(best["aspect"], t))
        print(f"angle to the true aspect: {math.degrees(math.acos(max(-1.0, min(1.0, cos)))):.1f}°")

# %% A bad image gets an error reply, not a crash
try:
    client.policy(id, "aspect", {"object": args.object, "png": base64.b64encode(b"not a png").decode()})
except PrehendError as e:
    print(f"bad image refused ({e.code}): {e.message}")
client.close()
