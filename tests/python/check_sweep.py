"""A sweep's answer (`dyad sweep ID --format json`) against scipy and the MLflow client: the rows
are sorted by their mean over the leave-one-out folds, and for the best against each other
combination, scipy.stats.wilcoxon on the same folds (its defaults) and Holm's step-down
correction computed here give the statistic, p-value and corrected p-value the table says. With
a server URL, MlflowClient.search_runs filtered on the sweep's tag finds exactly its runs, with
the swept keys among their params. Prints "sweep ok ..." on success.

usage: check_sweep.py TABLE.json [MLFLOW_URL EXPERIMENT_NAME]
"""
import json
import math
import sys

from scipy.stats import wilcoxon

table = json.load(open(sys.argv[1]))
rows = table["rows"]
best = rows[0]
assert best["best"] and best["rank"] == 1, best


def mean(r):
    return sum(v for _, v in r["folds"]) / len(r["folds"])


means = [mean(r) for r in rows]
assert means == sorted(means), means

best_folds = dict(best["folds"])
tested = []
for r in rows[1:]:
    theirs = dict(r["folds"])
    diffs = [theirs[f] - v for f, v in best["folds"] if f in theirs]
    got = r["wilcoxon"]
    if got is None:
        assert all(d == 0 for d in diffs), r
        continue
    want = wilcoxon(diffs)
    assert got["n"] == sum(d != 0 for d in diffs), (got, diffs)
    assert got["statistic"] == want.statistic, (got, want)
    # Both are exact for these few folds: the same fraction over 2^n, up to float summation.
    assert math.isclose(got["p_value"], want.pvalue, rel_tol=1e-12), (got, want)
    tested.append((r, want.pvalue))

# Holm: the i-th smallest of m p-values times (m - i), never below the one before, at most 1.
m = len(tested)
assert table["comparisons"] == m, (table["comparisons"], m)
order = sorted(range(m), key=lambda i: tested[i][1])
adjusted = [0.0] * m
floor = 0.0
for rank, i in enumerate(order):
    floor = max(floor, min(1.0, (m - rank) * tested[i][1]))
    adjusted[i] = floor
for (r, _), h in zip(tested, adjusted):
    assert math.isclose(r["p_holm"], h, rel_tol=1e-12), (r["run"], r["p_holm"], h)

said = f"sweep ok: {len(rows)} rows, {m} comparisons as scipy.stats.wilcoxon and Holm"
if len(sys.argv) > 2:
    from mlflow.tracking import MlflowClient

    url, name = sys.argv[2], sys.argv[3]
    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name(name)
    found = client.search_runs([exp.experiment_id], filter_string=f"tags.`dyad.sweep` = '{table['sweep']}'")
    ids = sorted(int(r.info.run_id) for r in found)
    assert ids == sorted(r["run"] for r in rows), (ids, [r["run"] for r in rows])
    for run in found:
        row = next(r for r in rows if r["run"] == int(run.info.run_id))
        for key in table["keys"]:
            assert float(run.data.params[key]) == float(row["values"][key]), (key, run.data.params, row)
    assert client.search_runs([exp.experiment_id], filter_string="tags.`dyad.sweep` = '999'") == []
    said += f"; MLflow finds its {len(ids)} runs by tags.`dyad.sweep`"
print(said)
