"""Fit scikit-learn's GaussianMixture the way dyad-gmm's tests compare against.

Usage: sklearn_fit.py DATA.csv K   ->  {"score": mean log-likelihood on DATA, "n_iter", "converged"}
"""
import json
import sys

import numpy as np
from sklearn.mixture import GaussianMixture

X = np.loadtxt(sys.argv[1], delimiter=",", ndmin=2)
gmm = GaussianMixture(
    n_components=int(sys.argv[2]),
    covariance_type="full",
    random_state=0,
    reg_covar=1e-6,
    max_iter=200,
    tol=1e-4,
).fit(X)
print(json.dumps({"score": gmm.score(X), "n_iter": int(gmm.n_iter_), "converged": bool(gmm.converged_)}))
