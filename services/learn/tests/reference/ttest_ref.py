"""Reference values for prehend-learn's paired t-test (scipy, not our code).

stdin: {"pairs": [[[a...], [b...]], ...], "t": [[t, df], ...]}
stdout: {"pairs": [[statistic, pvalue], ...], "t": [2 * stats.t.sf(|t|, df), ...]}
"""
import json
import sys

from scipy import stats

q = json.load(sys.stdin)
out = {
    "pairs": [[float(r.statistic), float(r.pvalue)] for r in (stats.ttest_rel(a, b) for a, b in q["pairs"])],
    "t": [float(2 * stats.t.sf(abs(t), df)) for t, df in q["t"]],
}
json.dump(out, sys.stdout)
