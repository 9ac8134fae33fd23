"""scikit-learn's own checks on the array estimators: the perception and context classifiers."""

from __future__ import annotations

from sklearn.utils.estimator_checks import parametrize_with_checks

from pqsr.context.classifier import ContextClassifier
from pqsr.perception.classifier import FeatureClassifier


@parametrize_with_checks(
    [
        FeatureClassifier(),
        FeatureClassifier(combination="product"),
        FeatureClassifier(combination="multivariate"),
        FeatureClassifier(combination="mixture"),
        ContextClassifier(),
    ]
)
def test_sklearn_compatible_estimator(estimator, check):
    """No check is skipped."""
    check(estimator)
