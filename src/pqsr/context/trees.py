"""Gradient-boosted trees as plain arrays: fitted by scikit-learn, evaluated and saved here.

:class:`BoostedTrees` fits scikit-learn's ``HistGradientBoostingClassifier`` (multinomial
log-loss, seeded) and keeps each regression tree as five arrays (feature, threshold, left,
right, value), so that a model file holds it as JSON, is validated field by field when read,
and predicts without scikit-learn's private objects. Prediction walks every tree level by
level for all rows at once; a row goes left where ``x[feature] <= threshold``.
"""

from __future__ import annotations

from typing import Any, ClassVar, cast

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.ensemble import HistGradientBoostingClassifier

from ..core.params import Constraint, Interval, validate_params
from ..core.params import is_number as _number

MAX_NODES = 1 << 12
"""Most nodes a tree read from a file may have (a fit here makes at most 2 * 15 - 1), which
also bounds how deep a walk down it goes."""

MAX_VALUE = 1e6
"""Bound on every threshold, leaf value and baseline read from a file."""


class BoostedTrees(BaseEstimator):  # type: ignore[misc]  # sklearn is untyped
    """A multinomial gradient-boosted tree ensemble over integer class indices.

    Parameters
    ----------
    iterations : int, default 100
        Boosting rounds (one tree per class per round).
    learning_rate : float, default 0.1
    max_leaf_nodes : int, default 15
    l2_regularization : float, default 1.0
    seed : int, default 0

    A scikit-learn estimator (``clone``, ``get_params`` and ``set_params`` work); it predicts
    from its own arrays, not from the scikit-learn model it was fitted with.

    Attributes
    ----------
    classes_ : ndarray of int, shape (L,)
        Class indices seen in training; the columns of :meth:`predict_proba`.
    n_features_in_ : int
    baseline_ : ndarray of shape (L,)
        Raw score before any tree.
    trees_ : list of dict
        Each with ``column`` (the class it adds to) and arrays ``feature``, ``threshold``,
        ``left``, ``right``, ``value`` (shape (nodes,); ``feature`` -1 at a leaf).

    Examples
    --------
    >>> X = np.array([[0.0], [0.1], [1.0], [1.1]] * 10)
    >>> model = BoostedTrees(iterations=5).fit(X, np.array([0, 0, 1, 1] * 10))
    >>> model.predict_proba(np.array([[0.05], [1.05]])).argmax(axis=1).tolist()
    [0, 1]
    """

    def __init__(
        self,
        iterations: int = 100,
        learning_rate: float = 0.1,
        max_leaf_nodes: int = 15,
        l2_regularization: float = 1.0,
        seed: int = 0,
    ) -> None:
        self.iterations = iterations
        self.learning_rate = learning_rate
        self.max_leaf_nodes = max_leaf_nodes
        self.l2_regularization = l2_regularization
        self.seed = seed

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        "iterations": [Interval(1, 10_000, whole=True)],
        "learning_rate": [Interval(0, 1, closed="right")],
        "max_leaf_nodes": [Interval(2, 2**10, whole=True)],
        "l2_regularization": [Interval(0, 1e6)],
        "seed": [Interval(0, 2**32 - 1, whole=True)],
    }
    """What each hyper-parameter accepts (:func:`pqsr.core.params.validate_params`)."""

    def _check_params(self) -> None:
        """Refuse hyper-parameters outside :attr:`_parameter_constraints` (a ValueError)."""
        validate_params(self.get_params(), self._parameter_constraints)

    def fit(self, X: np.ndarray, y: np.ndarray) -> BoostedTrees:
        """Fit on finite features ``X`` (n, F) and class indices ``y`` (n,).

        Returns
        -------
        self
        """
        self._check_params()
        X = np.asarray(X, dtype=float)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y) or not np.all(np.isfinite(X)):
            raise ValueError("BoostedTrees.fit takes finite features (n, F) and n labels")
        self.classes_ = np.unique(y).astype(np.int64)
        self.n_features_in_ = X.shape[1]
        self.trees_: list[dict[str, Any]] = []
        if len(self.classes_) < 2:
            self.baseline_ = np.zeros(1)
            return self
        model = HistGradientBoostingClassifier(
            max_iter=self.iterations,
            learning_rate=self.learning_rate,
            max_leaf_nodes=self.max_leaf_nodes,
            l2_regularization=self.l2_regularization,
            early_stopping=False,
            random_state=self.seed,
        ).fit(X, np.searchsorted(self.classes_, y))
        two = len(self.classes_) == 2  # one tree per round: the log-odds of the second class
        baseline = np.asarray(model._baseline_prediction, dtype=float).ravel()
        self.baseline_ = np.array([0.0, baseline[0]]) if two else baseline
        # scikit-learn keeps the fitted trees as node records; only the numeric split, the
        # children and the leaf value are needed to predict (no missing values here).
        for round_ in model._predictors:
            for k, predictor in enumerate(round_):
                nodes = predictor.nodes
                leaf = nodes["is_leaf"].astype(bool)
                self.trees_.append(
                    {
                        "column": 1 if two else k,
                        "feature": np.where(leaf, -1, nodes["feature_idx"]).astype(np.int64),
                        "threshold": np.where(leaf, 0.0, nodes["num_threshold"]).astype(float),
                        "left": np.where(leaf, 0, nodes["left"]).astype(np.int64),
                        "right": np.where(leaf, 0, nodes["right"]).astype(np.int64),
                        "value": np.where(leaf, nodes["value"], 0.0).astype(float),
                    }
                )
        if self.trees_:
            self._packed()  # made here, so that predicting leaves the estimator as it is
        return self

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Raw scores (logits): ndarray of shape (n, L).

        Every tree at once: the trees' nodes are packed into one set of arrays
        (:meth:`_packed`), each row of ``X`` stands at one node of each tree, and each step
        moves every (row, tree) pair down one level, so the work is a few array operations
        per level rather than per tree and level. The trees are packed deepest first and a
        leaf leads to itself, so the pairs still walking at a level are a prefix of the
        pairs, taken without selecting them.
        """
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"expected features of shape (n, {self.n_features_in_})")
        out = np.tile(self.baseline_, (len(X), 1))
        if not self.trees_ or not len(X):
            return out
        feature, threshold, left, right, value, roots, columns, walking = self._packed()
        n = len(X)
        node = np.repeat(roots, n)  # tree t's node for row r at t * n + r
        offsets = np.tile(np.arange(n) * X.shape[1], len(roots))  # row r's first value
        values = X.ravel()
        for trees in walking:  # the trees deeper than this level: a prefix of the pairs
            pairs = int(trees) * n
            here = node[:pairs]
            goes_left = values[offsets[:pairs] + feature[here]] <= threshold[here]
            node[:pairs] = np.where(goes_left, left[here], right[here])
        out += value[node].reshape(len(roots), n).T @ columns
        return out

    def _packed(self) -> tuple[np.ndarray, ...]:
        """The trees as one node array each (children shifted to the packed positions, a
        leaf its own child on both sides), the root of each tree, deepest tree first, a
        (trees, L) matrix that adds each tree to its class's logit, and for each level the
        number of trees deeper than it; made once for the trees at hand."""
        cached = getattr(self, "_packed_trees", None)
        if cached is not None and cached[0] is self.trees_:
            return cast("tuple[np.ndarray, ...]", cached[1])
        trees = self.trees_
        sizes = np.array([len(t["feature"]) for t in trees])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        shift = np.repeat(starts, sizes)  # each node's tree's first packed position

        def joined(key: str) -> np.ndarray:
            return np.concatenate([t[key] for t in trees])

        feature = joined("feature")
        leaf = feature < 0
        itself = np.arange(len(feature))
        left = np.where(leaf, itself, joined("left") + shift)
        right = np.where(leaf, itself, joined("right") + shift)
        depth = _tree_depths(starts, left, right, leaf)
        order = np.argsort(-depth, kind="stable")
        columns = np.zeros((len(trees), len(self.baseline_)))
        columns[np.arange(len(trees)), [int(t["column"]) for t in trees]] = 1.0
        walking = np.array([np.count_nonzero(depth > level) for level in range(depth.max())])
        packed = (
            np.where(leaf, 0, feature),  # a leaf reads any feature: both ways lead back
            joined("threshold"),
            left,
            right,
            joined("value"),
            starts[order],
            columns[order],
            walking.astype(np.int64),
        )
        self._packed_trees = (self.trees_, packed)
        return packed

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class probabilities: ndarray of shape (n, L), rows sum to 1."""
        logits = self.decision_function(X)
        logits -= logits.max(axis=1, keepdims=True)
        odds = np.exp(logits)
        return cast("np.ndarray", odds / odds.sum(axis=1, keepdims=True))

    def to_dict(self) -> dict[str, Any]:
        """The fitted ensemble as a JSON-ready mapping."""
        return {
            "params": self.get_params(),
            "classes": self.classes_.tolist(),
            "n_features": int(self.n_features_in_),
            "baseline": self.baseline_.tolist(),
            "trees": [
                {"column": int(t["column"]), **{k: t[k].tolist() for k in _TREE_ARRAYS}}
                for t in self.trees_
            ],
        }

    @classmethod
    def from_dict(cls, data: Any) -> BoostedTrees:
        """Rebuild from :meth:`to_dict` output, checking every field.

        Raises
        ------
        ValueError
            Naming the field that is missing, of the wrong shape or out of bounds, or a tree
            whose children do not form a tree.
        """
        if not isinstance(data, dict) or not isinstance(data.get("trees"), list):
            raise ValueError("the boosted context must be a mapping with a list of 'trees'")
        try:
            classes = _whole(data["classes"])
            n_features = data["n_features"]
            baseline = _real(data["baseline"])
        except (KeyError, TypeError, ValueError, OverflowError) as error:
            raise ValueError(f"incomplete boosted context ({error})") from None
        if classes is None or classes.ndim != 1 or not len(classes) or np.any(classes < 0):
            raise ValueError("boosted context 'classes' must be class indices")
        if np.any(np.diff(classes) <= 0):
            raise ValueError("boosted context 'classes' must be increasing")
        if type(n_features) is not int or not 0 < n_features <= 10**6:
            raise ValueError("boosted context 'n_features' must be a positive whole number")
        if baseline.shape != (max(len(classes), 1),) or not _bounded(baseline):
            raise ValueError(f"boosted context 'baseline' must be {len(classes)} numbers")
        params = data.get("params", {})  # files written before hold no parameters
        if not isinstance(params, dict) or not set(params) <= set(cls._parameter_constraints):
            raise ValueError(
                "boosted context 'params' must map some of "
                f"{', '.join(cls._parameter_constraints)} to values"
            )
        model = cls(**params)
        model._check_params()
        model.classes_, model.n_features_in_, model.baseline_ = classes, n_features, baseline
        model.trees_ = _trees(data["trees"], len(classes), n_features)
        if model.trees_:
            model._packed()
        return model


def _tree_depths(
    roots: np.ndarray, left: np.ndarray, right: np.ndarray, leaf: np.ndarray
) -> np.ndarray:
    """How many levels each tree's walk takes from its root to its deepest leaf.

    Breadth first, all trees at once: each level's inner nodes give the next level, so the
    work is one pass over the nodes (every node is the child of one node at most, which
    :func:`_tree` checks of a file's trees).

    Parameters
    ----------
    roots : ndarray of int, shape (T,)
        Each tree's root in the packed nodes.
    left, right : ndarray of int, shape (N,)
        Packed children (a leaf its own).
    leaf : ndarray of bool, shape (N,)

    Returns
    -------
    ndarray of int, shape (T,)

    Examples
    --------
    A stump and a tree whose left child splits again:

    >>> leaf = np.array([False, True, True, False, False, True, True, True])
    >>> left = np.array([1, 1, 2, 4, 6, 5, 6, 7])
    >>> right = np.array([2, 1, 2, 5, 7, 5, 6, 7])
    >>> _tree_depths(np.array([0, 3]), left, right, leaf).tolist()
    [1, 2]
    """
    depth = np.zeros(len(roots), dtype=np.int64)
    inner = ~leaf[roots]
    frontier, owners = roots[inner], np.flatnonzero(inner)  # a level's inner nodes, their trees
    level = 0
    while len(frontier):
        level += 1
        depth[owners] = level
        children = np.concatenate([left[frontier], right[frontier]])
        owners = np.concatenate([owners, owners])
        inner = ~leaf[children]
        frontier, owners = children[inner], owners[inner]
    return depth


_TREE_ARRAYS = ("feature", "threshold", "left", "right", "value")


def _whole(value: Any) -> np.ndarray | None:
    """``value`` as an int64 array if it is a list of whole JSON numbers (not booleans, not
    ``1.5``, not beyond 2^62), else None."""
    if not isinstance(value, list) or not set(map(type, value)) <= {int}:
        return None
    if not value:
        return np.zeros(0, dtype=np.int64)
    try:
        array = np.array(value, dtype=np.int64)
    except OverflowError:
        return None
    # compared both ways: the absolute value of -2^63 wraps round to itself
    return array if array.min() > -(2**62) and array.max() < 2**62 else None


def _real(value: Any) -> np.ndarray:
    """``value`` as a float array if it is a list of JSON numbers (not booleans)."""
    if not isinstance(value, list):
        raise ValueError("expected a list of numbers")
    if not set(map(type, value)) <= {int, float} and not all(_number(v) for v in value):
        raise ValueError("expected a list of numbers")  # (the set of types is the quick test)
    return np.array(value, dtype=float)


def _within(values: np.ndarray) -> np.ndarray:
    """Whether each value is finite and within +-MAX_VALUE (NaN compares false)."""
    return cast("np.ndarray", np.abs(values) <= MAX_VALUE)


def _bounded(values: np.ndarray) -> bool:
    return bool(np.all(_within(values)))


def _trees(data: list[Any], n_columns: int, n_features: int) -> list[dict[str, Any]]:
    """A file's trees, checked: every inner node's children come after it (so walking ends)
    and no node has two parents (so it is a tree), leaves have feature -1, features and
    columns are in range.

    Each tree's fields are read into arrays one tree at a time, and the checks then run on
    all trees' nodes at once (a model of 600 trees would otherwise make some ten thousand
    small numpy calls at load); a failed check names the first tree that fails it.
    """
    trees = [_tree_arrays(t, i, n_columns) for i, t in enumerate(data)]
    if not trees:
        return trees
    sizes = np.array([len(t["feature"]) for t in trees])
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    tree_of = np.repeat(np.arange(len(trees)), sizes)  # each node's tree
    every = {k: np.concatenate([t[k] for t in trees]) for k in _TREE_ARRAYS}
    feature, left, right = every["feature"], every["left"], every["right"]

    def refuse(bad: np.ndarray, problem: str) -> None:
        if bad.any():
            tree = int(tree_of[np.flatnonzero(bad)[0]])
            raise ValueError(f"boosted context tree {tree}: {problem}")

    bounded = _within(every["threshold"]) & _within(every["value"])
    refuse(~bounded, f"thresholds and values must be within +-{MAX_VALUE:g}")
    refuse((feature < -1) | (feature >= n_features), f"a feature index outside 0..{n_features - 1}")
    inner = feature >= 0
    nodes = np.arange(len(feature)) - start[tree_of]  # each node's index in its tree
    size = sizes[tree_of]
    for child in (left, right):
        outside = inner & ((child <= nodes) | (child >= size))
        refuse(outside, "a child must come after its node and inside the tree")
    children = np.concatenate([left, right]) + np.concatenate([start[tree_of]] * 2)
    counts = np.bincount(children[np.concatenate([inner, inner])], minlength=len(feature))
    refuse(counts > 1, "a node must be the child of one node at most")
    return trees


def _tree_arrays(data: Any, index: int, n_columns: int) -> dict[str, Any]:
    """One tree of a file as its column and arrays, each of one entry per node."""
    where = f"boosted context tree {index}"
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping")
    column = data.get("column")
    if type(column) is not int or not 0 <= column < n_columns:
        raise ValueError(f"{where}: 'column' must be a class column below {n_columns}")
    try:
        ints = {k: _whole(data[k]) for k in ("feature", "left", "right")}
        floats = {k: _real(data[k]) for k in ("threshold", "value")}
    except (KeyError, TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"{where} is incomplete ({error})") from None
    feature, left, right = ints["feature"], ints["left"], ints["right"]
    if feature is None or left is None or right is None:
        raise ValueError(f"{where}: 'feature', 'left' and 'right' must be whole numbers")
    arrays: dict[str, np.ndarray] = {"feature": feature, "left": left, "right": right, **floats}
    n = len(arrays["feature"])
    if not 0 < n <= MAX_NODES or any(a.shape != (n,) for a in arrays.values()):
        raise ValueError(f"{where}: its arrays must have one entry per node (1 to {MAX_NODES})")
    return {"column": column, **arrays}
