#!/usr/bin/env python3
"""Benchmark: dyad-gmm's `fit` (linfa k-means start, our EM) against scikit-learn's GaussianMixture
on the same points, same K, max_iter, tol and reg_covar, in one script on the same machine. Prints
the median wall time of each, the ratio ours/sklearn, the time each spends in its k-means
initialisation and the mean log-likelihood each fit reaches.

Usage: bench/gmm_vs_sklearn.py DATA.csv FIT_BENCH_BINARY K REPEATS
"""
import json
import os
import statistics
import subprocess
import sys
import time


def sklearn_child(csv, k, repeats):
    """Runs in a child so that OMP_NUM_THREADS is set before numpy and sklearn load."""
    import numpy as np
    from sklearn.cluster import KMeans
    from sklearn.mixture import GaussianMixture
    from threadpoolctl import threadpool_info

    X = np.loadtxt(csv, delimiter=",")
    fit_s, init_s = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        gmm = GaussianMixture(
            n_components=k, covariance_type="full", random_state=0, reg_covar=1e-6, max_iter=200, tol=1e-4
        ).fit(X)
        fit_s.append(time.perf_counter() - t0)
        # What GaussianMixture's init="kmeans" runs before EM.
        t0 = time.perf_counter()
        KMeans(n_clusters=k, n_init=1, random_state=0).fit(X)
        init_s.append(time.perf_counter() - t0)
    threads = sorted({(p["internal_api"], p["num_threads"]) for p in threadpool_info()})
    print(json.dumps({
        "seconds": fit_s, "init_seconds": init_s, "mean_log_likelihood": gmm.score(X),
        "n_iter": int(gmm.n_iter_), "converged": bool(gmm.converged_), "threads": threads,
    }))


def run_json(cmd, **env):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env={**os.environ, **env})
    return json.loads(out.stdout)


def main():
    if sys.argv[1] == "--sklearn-child":
        return sklearn_child(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    csv, binary, k, repeats = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
    n = sum(1 for _ in open(csv))
    child = [sys.executable, __file__, "--sklearn-child", csv, k, repeats]
    med = lambda r, key="seconds": statistics.median(r[key])
    print(f"{n} points, 4-D, K = {k}, max_iter 200, tol 1e-4, reg_covar 1e-6; median of {repeats} runs")
    print(f"{'setting':<34}{'ours s':>9}{'sklearn s':>11}{'ratio':>8}{'ours init s':>13}{'sk init s':>11}")
    for label, ours_env, sk_env in [
        ("1 thread (RAYON/OMP_NUM_THREADS=1)", {"RAYON_NUM_THREADS": "1"}, {"OMP_NUM_THREADS": "1"}),
        ("default threads (2 cores)", {}, {}),
    ]:
        ours = run_json([binary, "time", csv, k, repeats], **ours_env)
        init = run_json([binary, "init", csv, k, repeats], **ours_env)
        sk = run_json(child, **sk_env)
        print(f"{label:<34}{med(ours):>9.3f}{med(sk):>11.3f}{med(ours) / med(sk):>7.2f}x"
              f"{med(init):>13.3f}{med(sk, 'init_seconds'):>11.3f}")
    print(f"mean log-likelihood: ours {ours['mean_log_likelihood']:.6f}, sklearn {sk['mean_log_likelihood']:.6f} "
          f"(sklearn: {sk['n_iter']} EM iterations, converged {sk['converged']}, thread pools {sk['threads']})")


if __name__ == "__main__":
    main()
