"""The mean of paired differences and the half-width of its 95% interval (Student's t with n - 1
degrees of freedom), shared by the table scripts of docs/ (robustness-table, hks-folds-table)."""
import math
import statistics

from scipy import stats


def mean_interval(differences):
    """(mean, half-width); the half-width is NaN for fewer than two differences."""
    n = len(differences)
    mean = statistics.mean(differences)
    if n < 2:
        return mean, float("nan")
    return mean, stats.t.ppf(0.975, n - 1) * statistics.stdev(differences) / math.sqrt(n)
