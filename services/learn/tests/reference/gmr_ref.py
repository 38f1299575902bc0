"""Reference Gaussian mixture regression for prehend-learn's GMR cross-check test (the Python `gmr`
package, not our code).

stdin, one JSON object:
    {"gmm": {"weights": [w, ...], "means": [[m, ...], ...],
             "covariances": [[[c, ...], ...], ...]},
     "cases": [{"in_indices": [i, ...],      # input dimensions, in the order of X's columns
                "X": [[x, ...], ...]}, ...]}  # query inputs, one row per query
stdout, one JSON object:
    {"gmr": "<version>",
     "cases": [{"out_indices": [o, ...],      # gmr's output dimensions (ascending complement)
                "predict": [[y, ...], ...],   # GMM.predict(in_indices, X)
                "conditions": [{"priors": [h, ...],           # GMM.condition(in_indices, x)
                                "means": [[m, ...], ...],
                                "covariances": [[[c, ...], ...], ...],
                                # law of total covariance of that conditional (numpy on gmr's
                                # priors/means/covariances; gmr has no such method)
                                "total_covariance": [[c, ...], ...]}, ...]}, ...]}

The mixture is built as gmr.GMM(n_components, priors, means, covariances).
"""
import json
import sys

import gmr
import numpy as np
from gmr import GMM


def main():
    req = json.load(sys.stdin)
    g = req["gmm"]
    priors = np.asarray(g["weights"], dtype=np.float64)
    means = np.asarray(g["means"], dtype=np.float64)
    covs = np.asarray(g["covariances"], dtype=np.float64)
    model = GMM(n_components=len(priors), priors=priors, means=means, covariances=covs)
    d = means.shape[1]
    cases = []
    for case in req["cases"]:
        idx = np.asarray(case["in_indices"], dtype=int)
        x = np.asarray(case["X"], dtype=np.float64)
        out_idx = [i for i in range(d) if i not in set(idx.tolist())]
        conditions = []
        for row in x:
            c = model.condition(idx, row)
            mean = c.priors @ c.means
            total = sum(
                h * (s + np.outer(m - mean, m - mean))
                for h, m, s in zip(c.priors, c.means, c.covariances)
            )
            conditions.append(
                {
                    "priors": c.priors.tolist(),
                    "means": c.means.tolist(),
                    "covariances": c.covariances.tolist(),
                    "total_covariance": total.tolist(),
                }
            )
        cases.append(
            {
                "out_indices": out_idx,
                "predict": model.predict(idx, x).tolist(),
                "conditions": conditions,
            }
        )
    json.dump({"gmr": gmr.__version__, "cases": cases}, sys.stdout)


if __name__ == "__main__":
    main()
