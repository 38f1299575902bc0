#!/usr/bin/env python3
"""Turns a reactive reach's timeline (JSON, written by `prehend trial show ... --rrd FILE`)
into a rerun recording (.rrd): the object, the clutter and the hand's palm and fingertips
over time, the hand-clutter contacts (sized by impulse), the ECV descriptors, the fields'
pushes and the motor primitives' set-points.

Usage: reach_rrd.py TIMELINE.json OUT.rrd
Open the result with `rerun OUT.rrd` (pip install rerun-sdk).

The timeline's format ("prehend-reach-timeline/1") is documented in docs/reactive.md,
"Recordings".
"""

import json
import sys

FORMAT = "prehend-reach-timeline/1"
# Half the length an ECV descriptor is drawn with (m): the descriptors are ~1 cm edge segments.
ECVD_HALF = 0.005
# Metres of arrow per unit of the reaching field's push.
PUSH_SCALE = 0.05
# A cylinder's axis is its pose's local y (rapier); rerun's is local z: turn z onto y.
Z_TO_Y = [-0.7071067811865476, 0.0, 0.0, 0.7071067811865476]


def fail(message):
    print(f"reach_rrd: {message}", file=sys.stderr)
    sys.exit(2)


def load(path):
    try:
        with open(path) as f:
            timeline = json.load(f)
    except (OSError, ValueError) as e:
        fail(f"cannot read the timeline {path}: {e}")
    if timeline.get("format") != FORMAT:
        fail(f"{path} is not a {FORMAT} timeline (format {timeline.get('format')!r})")
    return timeline


def log_shape(rr, path, shape, colour):
    if shape["shape"] == "cylinder":
        rr.log(path, rr.Transform3D(quaternion=rr.Quaternion(xyzw=Z_TO_Y)), static=True)
        rr.log(
            path,
            rr.Cylinders3D(
                lengths=[2.0 * shape["half_height"]],
                radii=[shape["radius"]],
                colors=[colour],
                fill_mode="solid",
            ),
            static=True,
        )
    else:
        rr.log(
            path,
            rr.Boxes3D(half_sizes=[shape["half_extents"]], colors=[colour], fill_mode="solid"),
            static=True,
        )


def pose(rr, path, p):
    rr.log(
        path,
        rr.Transform3D(translation=p["position"], quaternion=rr.Quaternion(xyzw=p["rotation"])),
    )


def segments(descriptors):
    return [
        [
            [c - ECVD_HALF * d for c, d in zip(e["position"], e["direction"])],
            [c + ECVD_HALF * d for c, d in zip(e["position"], e["direction"])],
        ]
        for e in descriptors
    ]


def main():
    if len(sys.argv) != 3:
        fail("usage: reach_rrd.py TIMELINE.json OUT.rrd")
    timeline = load(sys.argv[1])
    try:
        import rerun as rr
    except ImportError:
        fail("the Python rerun SDK is not installed: pip install rerun-sdk")

    rr.init("prehend_reach", spawn=False)
    rr.save(sys.argv[2])
    rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log_shape(rr, "world/object/shape", timeline["object_shape"], [40, 40, 40])
    for i, shape in enumerate(timeline["clutter_shapes"]):
        log_shape(rr, f"world/clutter/{i}/shape", shape, [150, 150, 150])
    rr.log(
        "world/ecvd/object",
        rr.LineStrips3D(segments(timeline["object_ecvds"]), colors=[[30, 120, 220]]),
        static=True,
    )
    rr.log(
        "world/ecvd/obstacles",
        rr.LineStrips3D(segments(timeline["obstacle_ecvds"]), colors=[[230, 120, 20]]),
        static=True,
    )
    planned = [f["setpoint"]["palm"]["position"] for f in timeline["frames"] if f["setpoint"]]
    if planned:
        rr.log(
            "world/dmp/planned_path",
            rr.LineStrips3D([planned], colors=[[60, 170, 60]]),
            static=True,
        )

    for frame in timeline["frames"]:
        rr.set_time("time", duration=frame["t"])
        pose(rr, "world/object", frame["object"])
        for i, p in enumerate(frame["clutter"]):
            pose(rr, f"world/clutter/{i}", p)
        palm = frame["palm"]["position"]
        rr.log("world/hand/palm", rr.Points3D([palm], radii=[0.008], colors=[[200, 30, 30]]))
        rr.log(
            "world/hand/fingers",
            rr.LineStrips3D([[palm, tip] for tip in frame["tips"]], colors=[[200, 30, 30]]),
        )
        rr.log("world/hand/tips", rr.Points3D(frame["tips"], radii=[0.005]))
        contacts = frame["contacts"]
        rr.log(
            "world/contacts",
            rr.Points3D(
                [c["point"] for c in contacts],
                radii=[0.003 + 0.2 * c["impulse"] for c in contacts],
                colors=[[255, 0, 255]],
            ),
        )
        rr.log("stage", rr.TextLog(frame["stage"]))
        for j, q in enumerate(frame["joints"]):
            rr.log(f"hand/joints/{j}", rr.Scalars(q))
        s = frame["setpoint"]
        if s is None:
            continue
        rr.log("world/dmp/setpoint", rr.Points3D([s["palm"]["position"]], radii=[0.006]))
        rr.log("dmp/phase", rr.Scalars(s["phase"]))
        for f, a in enumerate(s["apertures"]):
            rr.log(f"dmp/aperture/{f}", rr.Scalars(a))
        for f, u in enumerate(s["finger_push"]):
            rr.log(f"fields/finger_push/{f}", rr.Scalars(u))
        rr.log(
            "world/fields/reach_push",
            rr.Arrows3D(
                origins=[palm],
                vectors=[[PUSH_SCALE * u for u in s["reach_push"]]],
                colors=[[230, 120, 20]],
            ),
        )
    rr.disconnect()


if __name__ == "__main__":
    main()
