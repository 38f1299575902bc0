"""Reference μ₀ and Ferrari–Canny for prehend-learn's cross-check test (scipy, not our code).

stdin, one case per line: "mu edges cx cy cz" then, for each contact, 12 numbers
p(3) n(3) t1(3) t2(3).  stdout, one line per case: "mu0_lin fc".

* mu0_lin: bisection on μ, each step an LP (scipy.optimize.linprog, HiGHS) on friction cones
  linearised with M = 64 edges (an inner approximation, so mu0 <= mu0_lin <= mu0 / cos(pi/M));
  normalisation: total normal force 1; zero net force and moment about the centre, moments
  scaled by the largest contact distance.
* fc: the Ferrari–Canny L1 metric from scipy.spatial.ConvexHull (Qhull) facet equations over the
  primitive wrenches of the given cone edges and tangent basis: min facet distance to the origin,
  0 when the origin is not strictly inside or the hull is degenerate.
"""
import sys

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial import QhullError

M = 64
MU_MAX = 10.0


def primitives(contacts, center, mu, edges):
    lam = max(np.linalg.norm(p - center) for p, _, _, _ in contacts) or 1.0
    cols = []
    for p, n, t1, t2 in contacts:
        r = (p - center) / lam
        for j in range(edges):
            th = 2.0 * np.pi * j / edges
            f = n + mu * (np.cos(th) * t1 + np.sin(th) * t2) if mu > 0 else n
            cols.append(np.concatenate([f, np.cross(r, f)]))
    return np.array(cols)


def feasible(contacts, center, mu):
    w = primitives(contacts, center, mu, M if mu > 0 else 1)
    k = w.shape[0]
    a_eq = np.vstack([w.T, np.ones((1, k))])
    b_eq = np.concatenate([np.zeros(6), [1.0]])
    res = linprog(np.zeros(k), A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * k, method="highs")
    return res.status == 0


def mu0_lin(contacts, center):
    if len(contacts) < 2 or not feasible(contacts, center, MU_MAX):
        return float("inf")
    if feasible(contacts, center, 0.0):
        return 0.0
    lo, hi = 0.0, MU_MAX
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        if feasible(contacts, center, mid):
            hi = mid
        else:
            lo = mid
    return hi


def fc(contacts, center, mu, edges):
    w = primitives(contacts, center, mu, edges)
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    offsets = hull.equations[:, -1]  # normal . x + offset <= 0 inside, unit normals
    if np.any(offsets >= -1e-12):
        return 0.0
    return float(np.min(-offsets))


def main():
    for line in sys.stdin:
        v = [float(x) for x in line.split()]
        if not v:
            continue
        mu, edges, center = v[0], int(v[1]), np.array(v[2:5])
        rest = v[5:]
        contacts = []
        for i in range(0, len(rest), 12):
            c = np.array(rest[i : i + 12])
            contacts.append((c[0:3], c[3:6], c[6:9], c[9:12]))
        print(f"{mu0_lin(contacts, center):.12g} {fc(contacts, center, mu, edges):.12g}")


if __name__ == "__main__":
    main()
