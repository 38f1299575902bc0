"""`prehend bench em`'s baseline: scikit-learn's GaussianMixture on the same data from the same
initial mixtures. stdin: {"data": rows, "inits": [{weights, means, covariances}], "tol",
"reg_covar", "max_iter", "repeats"}; stdout: {"sklearn": version, "seconds": [per repeat],
"total_ll": [per init], "n_iter": [per init]}. Only the fits are timed."""
import json
import sys
import time
import warnings

import numpy as np
import sklearn
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

req = json.load(sys.stdin)
x = np.asarray(req["data"], dtype=np.float64)
models = []
for init in req["inits"]:
    covs = np.asarray(init["covariances"], dtype=np.float64)
    prec = np.linalg.inv(covs)
    models.append((np.asarray(init["weights"]), np.asarray(init["means"]), 0.5 * (prec + np.transpose(prec, (0, 2, 1)))))


def fit_all():
    out = []
    for w, m, p in models:
        gm = GaussianMixture(n_components=len(w), covariance_type="full", tol=req["tol"],
                             reg_covar=req["reg_covar"], max_iter=req["max_iter"], n_init=1,
                             init_params="random_from_data", weights_init=w, means_init=m,
                             precisions_init=p, random_state=0)
        gm.fit(x)
        out.append(gm)
    return out


seconds = []
with warnings.catch_warnings():
    warnings.simplefilter("ignore", ConvergenceWarning)
    for _ in range(req["repeats"]):
        t = time.perf_counter()
        fits = fit_all()
        seconds.append(time.perf_counter() - t)
json.dump({"sklearn": sklearn.__version__, "seconds": seconds,
           "total_ll": [float(g.score(x) * x.shape[0]) for g in fits],
           "n_iter": [int(g.n_iter_) for g in fits]}, sys.stdout)
