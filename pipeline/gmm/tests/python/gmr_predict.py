"""Gaussian Mixture Regression by the `gmr` package, from a mixture given by hand.

Usage: gmr_predict.py MIXTURE.json X.csv IN_DIMS   ->  {"predictions": [[...], ...]}
IN_DIMS is a comma-separated list of input dimensions; the outputs are all the others, in order.
"""
import json
import sys

import gmr
import numpy as np

mixture = json.load(open(sys.argv[1]))
X = np.loadtxt(sys.argv[2], delimiter=",", ndmin=2)
inputs = np.array([int(i) for i in sys.argv[3].split(",")])
weights, means, covs = (np.array(mixture[key]) for key in ("weights", "means", "covariances"))
model = gmr.GMM(n_components=len(weights), priors=weights, means=means, covariances=covs)
print(json.dumps({"predictions": model.predict(inputs, X).tolist()}))
