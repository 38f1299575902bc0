"""Reference DMP computations for services/learn/tests/dmp_reference.rs (JSON on stdin/stdout).

mode "lwr": the forcing term's targets from a demonstration with numpy.gradient, and each
basis function's weight by a weighted least-squares solve (numpy.linalg.lstsq).
mode "rollout": the movement_primitives package's DMP imitating the demonstration and run
open loop with its pure-Python RK4 step.
"""
import json
import sys

import numpy as np


def lwr(req):
    t = np.asarray(req["t"], float)
    y = np.asarray(req["y"], float)
    az, bz, ax = req["alpha_z"], req["beta_z"], req["alpha_x"]
    c = np.asarray(req["centers"], float)
    h = np.asarray(req["widths"], float)
    tau = t[-1] - t[0]
    dt = np.gradient(t)
    yd = np.empty_like(y)
    ydd = np.empty_like(y)
    for d in range(y.shape[1]):
        yd[:, d] = np.gradient(y[:, d]) / dt
    yd[-1] = 0.0
    for d in range(y.shape[1]):
        ydd[:, d] = np.gradient(yd[:, d]) / dt
    ydd[-1] = 0.0
    g, y0 = y[-1], y[0]
    f = (tau**2 * ydd - az * (bz * (g - y) - tau * yd)) / np.linalg.norm(g - y0)
    x = np.exp(-ax * (t - t[0]) / tau)
    weights = []
    for d in range(y.shape[1]):
        row = []
        for ci, hi in zip(c, h):
            s = np.sqrt(np.exp(-hi * (x - ci) ** 2))
            w, *_ = np.linalg.lstsq((s * x)[:, None], s * f[:, d], rcond=None)
            row.append(float(w[0]))
        weights.append(row)
    return {"x": x.tolist(), "f": f.T.tolist(), "weights": weights}


def rollout(req):
    from movement_primitives.dmp import DMP

    t = np.asarray(req["t"], float)
    y = np.asarray(req["y"], float)
    tau = t[-1] - t[0]
    dmp = DMP(n_dims=y.shape[1], execution_time=tau, dt=req["dt"],
              n_weights_per_dim=req["n_weights"])
    dmp.imitate(t, y)
    ft = dmp.forcing_term
    times, ys = dmp.open_loop(step_function="rk4")
    return {
        "alpha_y": dmp.alpha_y.tolist(),
        "beta_y": dmp.beta_y.tolist(),
        "alpha_x": float(ft.alpha_z),
        "centers": ft.centers.tolist(),
        "widths": ft.widths.tolist(),
        "weights": ft.weights_.tolist(),
        "phase": ft.phase(times).tolist(),
        "t": times.tolist(),
        "y": ys.tolist(),
    }


req = json.load(sys.stdin)
out = {"lwr": lwr, "rollout": rollout}[req["mode"]](req)
json.dump(out, sys.stdout)
