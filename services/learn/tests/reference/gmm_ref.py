"""Reference EM fits for prehend-learn's GMM cross-check test (scikit-learn, not our code).

stdin, one JSON object:
    {"tol": f, "reg_covar": f, "max_iter": i,
     "datasets": [{"data": [[x, ...], ...],            # rows are samples
                   "inits": [{"weights": [w, ...],
                              "means": [[m, ...], ...],
                              "covariances": [[[c, ...], ...], ...]}, ...]}, ...]}
stdout, one JSON object:
    {"sklearn": "<version>",
     "datasets": [{"fits": [{"total_ll": f,      # score(X) * n of the fitted model
                             "n_iter": i, "converged": b,
                             "bic": f,           # GaussianMixture.bic(X)
                             "lower_bound": f,   # lower_bound_ (mean, last E-step)
                             "n_parameters": i}, ...]}, ...]}

Each init is fitted by GaussianMixture(covariance_type="full", n_init=1) with
weights_init / means_init as given and precisions_init = inv(covariance) (symmetrised).
With all three given, init_params only decides what sklearn computes and then discards;
"random_from_data" is the cheapest.
"""
import json
import sys
import warnings

import numpy as np
import sklearn
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture


def fit(x, init, tol, reg_covar, max_iter):
    weights = np.asarray(init["weights"], dtype=np.float64)
    means = np.asarray(init["means"], dtype=np.float64)
    covs = np.asarray(init["covariances"], dtype=np.float64)
    precisions = np.linalg.inv(covs)
    precisions = 0.5 * (precisions + np.transpose(precisions, (0, 2, 1)))
    gm = GaussianMixture(
        n_components=len(weights),
        covariance_type="full",
        tol=tol,
        reg_covar=reg_covar,
        max_iter=max_iter,
        n_init=1,
        init_params="random_from_data",
        weights_init=weights,
        means_init=means,
        precisions_init=precisions,
        random_state=0,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm.fit(x)
    n = x.shape[0]
    return {
        "total_ll": float(gm.score(x) * n),
        "n_iter": int(gm.n_iter_),
        "converged": bool(gm.converged_),
        "bic": float(gm.bic(x)),
        "lower_bound": float(gm.lower_bound_),
        "n_parameters": int(gm._n_parameters()),
    }


def main():
    req = json.load(sys.stdin)
    out = []
    for ds in req["datasets"]:
        x = np.asarray(ds["data"], dtype=np.float64)
        fits = [
            fit(x, init, req["tol"], req["reg_covar"], req["max_iter"]) for init in ds["inits"]
        ]
        out.append({"fits": fits})
    json.dump({"sklearn": sklearn.__version__, "datasets": out}, sys.stdout)


if __name__ == "__main__":
    main()
