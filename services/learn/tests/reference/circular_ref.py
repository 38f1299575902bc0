"""Reference values for prehend-learn's circular statistics (scipy, not our code).

stdin, one JSON object:
    {"fits": [[angle, ...], ...],          # scipy.stats.vonmises.fit(x, fscale=1): ML kappa, loc
     "pdf": [[kappa, mu, theta], ...],     # scipy.stats.vonmises.pdf
     "bessel": [x, ...],                   # scipy.special.i0e, i1e
     "ks": [[[a...], [b...]], ...]}        # scipy.stats.ks_2samp(a, b).statistic
stdout, one JSON object:
    {"fits": [[kappa, loc], ...], "pdf": [f, ...], "bessel": [[i0e, i1e], ...], "ks": [f, ...]}
"""
import json
import sys

from scipy import special, stats

q = json.load(sys.stdin)
fits = []
for x in q["fits"]:
    kappa, loc, _ = stats.vonmises.fit(x, fscale=1)
    fits.append([float(kappa), float(loc)])
out = {
    "fits": fits,
    "pdf": [float(stats.vonmises.pdf(t, k, loc=m)) for k, m, t in q["pdf"]],
    "bessel": [[float(special.i0e(x)), float(special.i1e(x))] for x in q["bessel"]],
    "ks": [float(stats.ks_2samp(a, b).statistic) for a, b in q["ks"]],
}
json.dump(out, sys.stdout)
