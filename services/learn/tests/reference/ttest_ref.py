"""Reference values for prehend-learn's paired t-test (scipy, not our code).

stdin: {"pairs": [[[a...], [b...]], ...], "t": [[t, df], ...], "means": [[x...], ...]}
stdout: {"pairs": [[statistic, pvalue], ...], "t": [2 * stats.t.sf(|t|, df), ...],
         "means": [[low, high] of stats.t.interval(0.95, n - 1, mean, sem), ...]}
"""
import json
import math
import sys

from scipy import stats

q = json.load(sys.stdin)
out = {
    "pairs": [[float(r.statistic), float(r.pvalue)] for r in (stats.ttest_rel(a, b) for a, b in q["pairs"])],
    "t": [float(2 * stats.t.sf(abs(t), df)) for t, df in q["t"]],
    "means": [
        [None if math.isnan(v) else float(v)
         for v in stats.t.interval(0.95, len(x) - 1, loc=sum(x) / len(x), scale=stats.sem(x))]
        for x in q.get("means", [])
    ],
}
json.dump(out, sys.stdout)
