"""Reference values for prehend-learn's orientation densities and eigengrasps (scipy and
scikit-learn, not our code).

stdin, one JSON object:
    {"kummer": [[a, b, x], ...],          # ln 1F1(a; b; x) by scipy.special.hyp1f1
     "kappas": [k, ...],                  # Watson and girdle moments by numerical integration
     "pca": {"data": [[...], ...], "min_explained": f},
     "ari": [[labels_a, labels_b], ...]}      # sklearn.metrics.adjusted_rand_score
stdout, one JSON object:
    {"kummer": [ln 1F1, ...],
     "watson": [{"ln_m": f, "mean_t": f}, ...],   # per kappa
     "girdle": [{"ln_integral": f, "mean_s": f}, ...],
     "pca": {"k": i, "components": [[...], ...], "ratio": [...], "mean": [...]},
     "ari": [f, ...]}

The Watson integrals use t = w^2, w = q.u in [0, 1] on S^3, whose uniform-sphere density is
(4/pi) sqrt(1 - w^2): M(1/2; 2; k) = (4/pi) int_0^1 exp(k w^2) sqrt(1 - w^2) dw, computed as
exp(k) times the integral of exp(k (w^2 - 1)) so that large k does not overflow.
"""
import json
import math
import sys

import numpy as np
from scipy import integrate, special
from sklearn.decomposition import PCA
from sklearn.metrics import adjusted_rand_score


def quad(f, k):
    # The integrand peaks within ~1/k of w = 1; tell quad where.
    pts = [max(0.0, 1.0 - 10.0 / k)] if k > 10 else None
    v, _ = integrate.quad(f, 0.0, 1.0, points=pts, limit=500, epsabs=0, epsrel=1e-13)
    return v


def main():
    req = json.load(sys.stdin)
    out = {"kummer": [math.log(special.hyp1f1(a, b, x)) for a, b, x in req["kummer"]]}
    watson, girdle = [], []
    for k in req["kappas"]:
        z = quad(lambda w: math.exp(k * (w * w - 1.0)) * math.sqrt(1.0 - w * w), k)
        t = quad(lambda w: w * w * math.exp(k * (w * w - 1.0)) * math.sqrt(1.0 - w * w), k)
        watson.append({"ln_m": k + math.log(4.0 / math.pi * z), "mean_t": t / z})
        zs, _ = integrate.quad(lambda s: math.exp(k * (s - 1.0)), 0.0, 1.0, epsabs=0, epsrel=1e-13)
        ms, _ = integrate.quad(lambda s: s * math.exp(k * (s - 1.0)), 0.0, 1.0, epsabs=0, epsrel=1e-13)
        girdle.append({"ln_integral": k + math.log(zs), "mean_s": ms / zs})
    out["watson"], out["girdle"] = watson, girdle
    data = np.array(req["pca"]["data"])
    pca = PCA(n_components=req["pca"]["min_explained"], svd_solver="full").fit(data)
    full = PCA(svd_solver="full").fit(data)
    out["pca"] = {
        "k": int(pca.n_components_),
        "components": pca.components_.tolist(),
        "ratio": full.explained_variance_ratio_.tolist(),
        "mean": pca.mean_.tolist(),
    }
    out["ari"] = [adjusted_rand_score(a, b) for a, b in req["ari"]]
    json.dump(out, sys.stdout)


main()
