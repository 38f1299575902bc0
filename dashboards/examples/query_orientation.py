#!/usr/bin/env python3
"""Notebook-style example: ask a vision experiment's `orientation` policy how to grasp a prism.

    prehend prism-image --family tri-prism --seed 7 --size 64 --out prism.png
    python3 dashboards/examples/query_orientation.py prism.png [--connect EP] [--id ID]

Run it against `prehend up --experiment vision-quick --serve` (part (a) learns on 64 × 64
images of prisms seen from above; the policy takes images of that size, seen the same way).
The image is sent as base64 PNG bytes; a raw array works too ({"width", "height", "pixels":
row-major intensities in [0, 1]}). The answer is the wrist yaw (rad, about the vertical) and
the grasp type (two- or three-finger) whose learned feature expects the lower μ₀, with its
confidence (the feature's KSD, its mode's κ, its response). Each `# %%` cell can be pasted
into a notebook.
"""

# %% Connect
import argparse
import base64
import sys
from pathlib import Path

import prehend_client
from prehend_client import PrehendError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("image", type=Path, help="a PNG image of a prism from above (prehend prism-image writes one)")
ap.add_argument("--connect", action="append", metavar="EP", help="Zenoh endpoint (default tcp/127.0.0.1:7447)")
ap.add_argument("--id", default=None, help="experiment id (default: the latest vision experiment)")
args = ap.parse_args()
try:
    client = prehend_client.connect(args.connect)
except PrehendError as e:
    sys.exit(f"cannot connect: {e.message}")

# %% Pick the experiment and look at its model
exps = [e for e in client.experiments() if e["kind"] == "vision"]
if args.id:
    exps = [e for e in exps if e["id"] == args.id]
if not exps:
    sys.exit("no vision experiment: run `prehend submit vision-quick` first")
id = exps[-1]["id"]
model = client.model(id, "orientation")["value"]["model"]
if model is None:
    sys.exit(f"experiment {id} has no orientation model yet (is part (a) still running?)")
features = [len(f) for f in model["features"]]
print(f"experiment {id}: features per grasp type (two-finger, three-finger) {features}, images {model['size']} px")

# %% Send the image from disk
png = base64.b64encode(args.image.read_bytes()).decode("ascii")
answer = client.policy(id, "orientation", {"png": png})
if not answer["recommended"]:
    print(f"no learned feature responds to {args.image}")
else:
    def mu0(m):
        return "unknown" if m is None else f"{m:.3f}"

    c = answer["confidence"]
    print(f"grasp: {answer['grasp']} at wrist yaw {answer['yaw_deg']:.1f}° "
          f"(expected μ0 {mu0(answer['expected_mu0'])}; KSD {c['ksd']:.2f}, κ {c['kappa']:.1f})")
    for name, r in answer["types"].items():
        if r is not None:
            print(f"  {name}: yaw {r['yaw_deg']:.1f}°, expected μ0 {mu0(r['expected_mu0'])}")

# %% A bad image gets an error reply, not a crash
try:
    client.policy(id, "orientation", {"width": 64, "height": 64, "pixels": [0.5]})
except PrehendError as e:
    print(f"bad image refused ({e.code}): {e.message}")
client.close()
