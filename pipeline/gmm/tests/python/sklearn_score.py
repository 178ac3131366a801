"""scikit-learn's GaussianMixture.score for a mixture given by hand (no fit), to test dyad-gmm's
density code apart from its fit.

Usage: sklearn_score.py DATA.csv MIXTURE.json...   ->  {"scores": [mean log-likelihood, ...]}
Each MIXTURE.json is dyad_gmm::Mixture as serde writes it: weights, means, covariances.
"""
import json
import sys

import numpy as np
from scipy import linalg
from sklearn.mixture import GaussianMixture



def score(mixture, X):
    weights, means, covs = (np.array(mixture[key]) for key in ("weights", "means", "covariances"))
    gmm = GaussianMixture(n_components=len(weights), covariance_type="full")
    gmm.weights_, gmm.means_, gmm.covariances_ = weights, means, covs
    # As sklearn.mixture._gaussian_mixture._compute_precision_cholesky does for "full".
    gmm.precisions_cholesky_ = np.array(
        [linalg.solve_triangular(linalg.cholesky(c, lower=True), np.eye(len(c)), lower=True).T for c in covs]
    )
    gmm.precisions_ = np.array([p @ p.T for p in gmm.precisions_cholesky_])
    gmm.n_features_in_ = X.shape[1]
    return gmm.score(X)


X = np.loadtxt(sys.argv[1], delimiter=",", ndmin=2)
print(json.dumps({"scores": [score(json.load(open(path)), X) for path in sys.argv[2:]]}))
