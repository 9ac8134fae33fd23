"""The perception model's file: a fitted FeatureClassifier with its feature names, as JSON."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import KnowledgeFileError
from ..perception import FeatureClassifier
from .atomic import write_text_atomic
from .files import read_json

FORMAT_NAME = "pqsr-perception"
FORMAT_VERSION = 1
_ARRAYS = ("class_prior_", "theta_", "var_", "weights_")


def save_perception(path: str | Path, model: FeatureClassifier, features: Sequence[str]) -> None:
    """Write a fitted classifier and the names of the features it takes, atomically."""
    if not hasattr(model, "theta_"):
        raise ValueError("the classifier is not fitted")
    if len(features) != model.n_features_in_:
        raise ValueError(f"{len(features)} feature names for {model.n_features_in_} features")
    document = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "features": list(features),
        "params": model.get_params(),
        "classes": [str(c) for c in model.classes_],
        **{name.rstrip("_"): getattr(model, name).tolist() for name in _ARRAYS},
    }
    if hasattr(model, "covariance_"):
        document["covariance"] = model.covariance_.tolist()
    document["params"]["weights"] = (
        model.weights if isinstance(model.weights, str) else list(map(float, model.weights))
    )
    write_text_atomic(path, json.dumps(document, indent=1) + "\n")


def load_perception(path: str | Path) -> tuple[FeatureClassifier, list[str]]:
    """Read a file written by :func:`save_perception`.

    Raises
    ------
    KnowledgeFileError
        If the file is missing, not JSON, of another format or version, or inconsistent.
    """
    path = Path(path)
    data = read_json(path, KnowledgeFileError)
    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise KnowledgeFileError(
            path, f'not a pqsr perception file (expected "format": "{FORMAT_NAME}")'
        )
    if data.get("format_version") != FORMAT_VERSION:
        raise KnowledgeFileError(
            path, f"format version {data.get('format_version')!r} is not supported (expected 1)"
        )
    try:
        model = FeatureClassifier(**data["params"])
        features = [str(f) for f in data["features"]]
        classes = np.array(data["classes"])
        n_c, n_f = len(classes), len(features)
        shapes = {"class_prior_": (n_c,), "theta_": (n_c, n_f), "var_": (n_c, n_f),
                  "weights_": (n_f,)}  # fmt: skip
        for name, shape in shapes.items():
            value = np.array(data[name.rstrip("_")], dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"'{name.rstrip('_')}' must be finite with shape {shape}")
            setattr(model, name, value)
        model.classes_ = classes
        model.n_features_in_ = n_f
        if model.combination == "multivariate":
            covariance = np.array(data["covariance"], dtype=float)
            if covariance.shape != (n_c, n_f, n_f):
                raise ValueError(f"'covariance' must have shape {(n_c, n_f, n_f)}")
            model.covariance_ = covariance
            model._cholesky = np.linalg.cholesky(covariance)
    except (KeyError, TypeError, ValueError, np.linalg.LinAlgError) as error:
        raise KnowledgeFileError(path, f"inconsistent perception file ({error})") from None
    return model, features
