"""The check of what a fitted estimator is asked to predict from, kept cheap.

scikit-learn's ``validate_data(estimator, X, reset=False)`` asks, of every input, whether it
is any of the data-frame types it knows; on the few rows of one scene that costs more than
many of the predictions it guards, and the learned model makes several per scene.
:func:`fitted_features` passes an input that is already what prediction needs straight
through and leaves every other to scikit-learn, its conversions and its messages.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.utils.validation import validate_data


def fitted_features(estimator: Any, X: Any) -> np.ndarray:
    """``X`` as the float array a fitted estimator predicts from.

    A finite 2-D float array with the fitted number of columns is taken as it is (as float64);
    anything else goes through scikit-learn's ``validate_data(..., reset=False)``.

    Parameters
    ----------
    estimator : fitted scikit-learn estimator (with ``n_features_in_``)
    X : array_like of shape (n, n_features_in_)

    Returns
    -------
    ndarray of float64, shape (n, n_features_in_)

    Raises
    ------
    ValueError
        scikit-learn's: not 2-D, another number of features, a NaN or infinite value.
    """
    if (
        isinstance(X, np.ndarray)
        and X.ndim == 2
        and X.dtype.kind == "f"
        and X.shape[1] == getattr(estimator, "n_features_in_", -1)
        and np.isfinite(X).all()
    ):
        return X.astype(np.float64, copy=False)
    return np.asarray(validate_data(estimator, X, reset=False, dtype=float))
