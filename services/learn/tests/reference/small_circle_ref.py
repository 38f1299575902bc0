"""Reference values for prehend-learn's small-circle densities (scipy, not our code).

stdin, one JSON object:
    {"normalisers": [[tau, nu, [mx, my, mz]], ...],   # the integral over S^2 by dblquad
     "fits": [[[x, y, z], ...], ...]}                 # ML by scipy.optimize from many starts
stdout, one JSON object:
    {"normalisers": [ln F, ...], "fits": [{"nll": f, "mu": [..], "tau": f, "nu": f}, ...]}

The integral is over the polar angle theta and azimuth phi of the sphere, in the world's axes
(not about mu), so it does not reuse the t = mu.a reduction our closed form rests on.
"""
import json
import math
import sys

import numpy as np
from scipy import integrate, optimize, special

q = json.load(sys.stdin)


def integral(tau, nu, mu):
    mu = np.asarray(mu) / np.linalg.norm(mu)

    def f(phi, theta):
        a = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
        return math.exp(-tau * (mu @ a - nu) ** 2) * math.sin(theta)

    v, _ = integrate.dblquad(f, 0.0, math.pi, 0.0, 2.0 * math.pi, epsabs=1e-13, epsrel=1e-11)
    return math.log(v)


def nll(p, a):
    th, ph, ltau, nu = p
    if not (math.log(1e-3) <= ltau <= math.log(1e5)) or abs(nu) > 5:
        return math.inf
    tau = math.exp(ltau)
    mu = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    s = math.sqrt(tau)
    n = abs(nu)  # F is even in nu; beyond 1, erf(-x) + erf(y) cancels: use erfc(x) - erfc(y)
    if n <= 1:
        bracket = special.erf(s * (1 - n)) + special.erf(s * (1 + n))
    else:
        bracket = special.erfc(s * (n - 1)) - special.erfc(s * (n + 1))
    if not bracket > 0:
        return math.inf
    ln_f = 1.5 * math.log(math.pi) - 0.5 * math.log(tau) + math.log(bracket)
    d = a @ mu - nu
    return float(tau * np.sum(d * d) + len(a) * ln_f)


fits = []
for pts in q["fits"]:
    a = np.asarray(pts)
    best = None
    for th in np.linspace(0.2, math.pi - 0.2, 4):
        for ph in np.linspace(-math.pi, math.pi, 6, endpoint=False):
            for nu in (0.0, 0.5, 0.9, 3.0):
                r = optimize.minimize(nll, [th, ph, math.log(50.0), nu], args=(a,), method="Nelder-Mead",
                                      options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000, "maxfev": 20000})
                if best is None or r.fun < best.fun:
                    best = r
    th, ph, ltau, nu = best.x
    mu = [math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)]
    fits.append({"nll": float(best.fun), "mu": mu, "tau": math.exp(ltau), "nu": float(nu)})

json.dump({"normalisers": [integral(t, n, m) for t, n, m in q["normalisers"]], "fits": fits}, sys.stdout)
