"""Reference p-values for prehend-learn's exact McNemar test (scipy, not our code).

stdin: [[only_a, only_b], ...] with only_a + only_b > 0
stdout: [scipy.stats.binomtest(only_a, only_a + only_b, 0.5).pvalue, ...]
"""
import json
import sys

from scipy import stats

pairs = json.load(sys.stdin)
json.dump([float(stats.binomtest(a, a + b, 0.5).pvalue) for a, b in pairs], sys.stdout)
