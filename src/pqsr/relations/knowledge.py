"""Learned spatial-semantic knowledge ``f(r, a, b)`` (Eq. 4, 5 and 15) and its file format.

For each relation r and ordered class pair (a, b), over the labelled training scenes:

* ``sums[r, a, b]``: the sum of ``r(t, s)`` over every pair of distinct objects of one scene
  with ``t`` of class a and ``s`` of class b;
* ``target_counts[a]``: the number of class-a objects;
* ``pair_counts[a, b]``: the number of such (t, s) pairs.

``f = sums / target_counts[a]`` (Eq. 15 as printed, ``denominator="targets"``; a class b
that is rarely beside a lowers f, and f may exceed 1 where a target has several b's) or
``f = sums / pair_counts[a, b]`` (the plain mean, ``denominator="pairs"``), plus the additive
``smoothing`` everywhere (default 1e-3), so that a pair never seen scores ``smoothing`` rather
than 0 and no class is ruled out by one missing observation. Raw sums and counts are kept apart
from the smoothing, so a saved file can be re-smoothed or merged.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from sklearn.base import BaseEstimator

from .._version import __version__
from ..core.params import Constraint, InstanceOf, Interval, Options, validate_params
from ..core.scene import Scene, Viewpoint, table_height
from ..errors import KnowledgeFileError, NotFittedError
from ..io.atomic import write_text_atomic
from ..io.files import check_header, read_json
from .fields import (
    DEFAULT_FI_FLOOR,
    VIEWER,
    FieldGrid,
    ReferenceMode,
    check_probabilities,
    field_intensity_from_expected,
    grid_targets,
    normalise_scores,
    reference_at_origin,
    reference_distribution,
    rerank_scores,
)
from .qualitative import (
    RELATION_NAMES,
    Boxes,
    RelationParams,
    check_relation_names,
    compute_relations,
    weighted_relations,
)

FORMAT_NAME = "pqsr-knowledge"
FORMAT_VERSION = 1
Denominator = Literal["targets", "pairs"]


MAX_SUM = 1e12
"""The largest count or sum a knowledge file may hold: far beyond any training set (a sum
grows by at most 1 per pair of objects), and small enough that nothing computed from it
overflows."""
MAX_TABLE_BYTES = 256 * 2**20
"""The largest relation table (relations x classes x classes, float64) a fit makes: 2,189
classes under the seven relations. Fitting and re-ranking hold a few tables of this size, so
a class set beyond it (12,000 names of clutter, say) is refused up front with its size."""


def check_table_size(n_relations: int, n_classes: int) -> None:
    """Refuse a class set whose relation table would pass :data:`MAX_TABLE_BYTES`.

    Raises
    ------
    ValueError
        Naming the class count and the table's size.
    """
    size = 8 * n_relations * n_classes * n_classes
    if size > MAX_TABLE_BYTES:
        most = int((MAX_TABLE_BYTES / (8 * max(n_relations, 1))) ** 0.5)
        raise ValueError(
            f"{n_classes:,} classes make a {n_relations} x {n_classes:,} x {n_classes:,} "
            f"relation table of {size / 2**30:.1f} GiB; at most {most:,} classes fit "
            f"{MAX_TABLE_BYTES // 2**20} MiB: merge classes (--class-map) or keep the common "
            "ones (--min-count)"
        )


class SpatialKnowledge(BaseEstimator):  # type: ignore[misc]  # sklearn is untyped
    """Spatial knowledge learned from labelled scenes, and the re-ranker built on it.

    Parameters
    ----------
    classes : sequence of str, optional
        The classes to learn, in this order. Objects of other classes (and unlabelled ones) are
        left out of learning. By default every class seen in the training scenes, sorted.
    relations : sequence of str, optional
        Relation names; all seven by default.
    relation_params : RelationParams, optional
        Parameters of the relations; they are saved with the knowledge.
    denominator : {"targets", "pairs"}, default "targets"
        Eq. 15 as printed, or the plain mean over pairs.
    smoothing : float, default 1e-3
        Added to every entry of ``f``.
    reference : {"soft", "hard"}, default "soft"
        How a reference's class is taken in the field intensity.
    fi_floor : float, default 0.01
        Floor on the field intensity, as a fraction of the object's largest.

    A scikit-learn estimator in its contract (``__init__`` stores the parameters and does
    nothing else, so ``clone``, ``get_params`` and ``set_params`` work), but ``fit`` takes
    scenes rather than ``(X, y)``: a pair's relation needs both objects and the viewer, so
    rows are not independent samples and scikit-learn's data checks do not apply.

    Attributes
    ----------
    classes_ : tuple of str
    relation_names_ : tuple of str
    sums_ : ndarray of shape (R, C, C)
    pair_counts_ : ndarray of shape (C, C)
    target_counts_ : ndarray of shape (C,)
    n_scenes_ : int
    size_sums_ : ndarray of shape (C, 3)
        Sums of the objects' extents per class (footprint sorted, longer side first).
    elevation_sums_ : ndarray of shape (C,)
        Sums of the objects' centre heights above the scene's table (above z = 0 without one).
    f_ : ndarray of shape (R, C, C)
        The learned ``f(r, a, b)``, target class a, reference class b.

    Examples
    --------
    >>> from pqsr.core.scene import SceneObject, default_viewpoint
    >>> kb = SceneObject.from_yaw("kb", "Keyboard", [0.5, 0.3, 0.02], 0.0, [0.45, 0.15, 0.04])
    >>> mouse = SceneObject.from_yaw("m", "Mouse", [0.85, 0.3, 0.02], 0.0, [0.06, 0.1, 0.04])
    >>> kb_ = SpatialKnowledge(smoothing=0.0).fit([Scene("s", (kb, mouse), default_viewpoint())])
    >>> kb_.classes_
    ('Keyboard', 'Mouse')
    >>> round(kb_.value("rightOf", "Mouse", "Keyboard"), 3)
    0.314
    """

    def __init__(
        self,
        classes: Sequence[str] | None = None,
        relations: Sequence[str] | None = None,
        relation_params: RelationParams | None = None,
        denominator: Denominator = "targets",
        smoothing: float = 1e-3,
        reference: ReferenceMode = "soft",
        fi_floor: float = DEFAULT_FI_FLOOR,
    ) -> None:
        self.classes = classes
        self.relations = relations
        self.relation_params = relation_params
        self.denominator = denominator
        self.smoothing = smoothing
        self.reference = reference
        self.fi_floor = fi_floor

    # -- learning -------------------------------------------------------------------------

    _parameter_constraints: ClassVar[dict[str, list[Constraint]]] = {
        "denominator": [Options(("targets", "pairs"))],
        "smoothing": [Interval(0, 1, closed="left")],
        "reference": [Options(("soft", "hard"))],
        "fi_floor": [Interval(0, 1)],
        "relation_params": [InstanceOf(RelationParams, optional=True)],
    }
    """What each hyper-parameter accepts (:func:`pqsr.core.params.validate_params`)."""

    def _check_params(self) -> None:
        """Refuse hyper-parameters outside :attr:`_parameter_constraints` (a ValueError)."""
        params = {name: getattr(self, name) for name in self._parameter_constraints}
        validate_params(params, self._parameter_constraints)

    def params_to_dict(self) -> dict[str, Any]:
        """The hyper-parameters, JSON-ready (as a model file holds a paper model's)."""
        return {
            "classes": None if self.classes is None else list(self.classes),
            "relations": None if self.relations is None else list(self.relations),
            "relation_params": (
                None if self.relation_params is None else self.relation_params.to_dict()
            ),
            "denominator": self.denominator,
            "smoothing": self.smoothing,
            "reference": self.reference,
            "fi_floor": self.fi_floor,
        }

    @classmethod
    def params_from_dict(cls, data: dict[str, Any]) -> SpatialKnowledge:
        """An unfitted knowledge from :meth:`params_to_dict`'s output, its parameters checked
        (a ValueError or TypeError names the one at fault)."""
        params = dict(data)
        if isinstance(params.get("relation_params"), dict):
            params["relation_params"] = RelationParams.from_dict(params["relation_params"])
        knowledge = cls(**params)
        knowledge._check_params()
        return knowledge

    def fit(self, scenes: Iterable[Scene]) -> SpatialKnowledge:
        """Learn ``f`` from labelled scenes.

        Parameters
        ----------
        scenes : iterable of Scene
            Labelled scenes; unlabelled objects and objects of other classes are ignored.

        Returns
        -------
        self
        """
        self._check_params()
        scenes = list(scenes)
        if self.classes is None:
            classes = sorted({o.label for s in scenes for o in s.objects if o.label is not None})
        else:
            classes = list(self.classes)
            if len(set(classes)) != len(classes) or not all(isinstance(c, str) for c in classes):
                raise ValueError(f"classes must be distinct strings; got {classes}")
        if not classes:
            raise ValueError("no labelled objects to learn from")
        self.classes_ = tuple(classes)
        self.relation_names_ = check_relation_names(self.relations)
        self.relation_params_ = (
            RelationParams() if self.relation_params is None else self.relation_params
        )
        n_r, n_c = len(self.relation_names_), len(classes)
        check_table_size(n_r, n_c)
        self.sums_ = np.zeros((n_r, n_c, n_c))
        self.pair_counts_ = np.zeros((n_c, n_c))
        self.target_counts_ = np.zeros(n_c)
        self.size_sums_ = np.zeros((n_c, 3))
        self.elevation_sums_ = np.zeros(n_c)
        index = {c: i for i, c in enumerate(classes)}
        for scene in scenes:
            keep = [i for i, o in enumerate(scene.objects) if o.label in index]
            if not keep:
                continue
            onehot = np.zeros((len(keep), n_c))
            codes = [index[str(scene.objects[i].label)] for i in keep]
            onehot[np.arange(len(keep)), codes] = 1.0
            # sum over pairs of r(t, s) by the classes of t and s: onehot^T R onehot, with
            # R @ onehot taken a block of targets at a time (memory bounded in the objects).
            by_reference_class = weighted_relations(
                Boxes.of(scene).take(keep),
                scene.viewpoint.rotation,
                onehot,
                self.relation_params_,
                self.relation_names_,
            )
            self.sums_ += np.einsum("tc,rtd->rcd", onehot, by_reference_class)
            counts = onehot.sum(axis=0)
            self.target_counts_ += counts
            self.pair_counts_ += np.outer(counts, counts) - np.diag(counts)
            sizes = scene.extents[keep].copy()
            sizes[:, :2] = np.sort(sizes[:, :2], axis=1)[:, ::-1]
            self.size_sums_ += onehot.T @ sizes
            self.elevation_sums_ += onehot.T @ (scene.centres[keep, 2] - table_height(scene))
        self.n_scenes_ = len(scenes)
        self.f_ = self._smoothed()
        return self

    def _smoothed(self) -> np.ndarray:
        if self.denominator == "targets":
            denominator = np.broadcast_to(self.target_counts_[None, :, None], self.sums_.shape)
        else:
            denominator = np.broadcast_to(self.pair_counts_[None], self.sums_.shape)
        mean = np.divide(
            self.sums_, denominator, out=np.zeros_like(self.sums_), where=denominator > 0
        )
        return mean + self.smoothing

    def typical_box(self, label: str) -> tuple[np.ndarray, float]:
        """Mean extents ``(w, h, d)`` (w the longer footprint side) and centre height of a class.

        Returns
        -------
        extents : ndarray of shape (3,)
        elevation : float
            Mean height of the centre above the table, metres.
        """
        self._check_fitted()
        i = self._index(self.classes_, label, "class")
        n = max(self.target_counts_[i], 1.0)
        if self.target_counts_[i] == 0:
            raise ValueError(f"no {label} objects were seen in training; it has no typical size")
        return self.size_sums_[i] / n, float(self.elevation_sums_[i] / n)

    def field_grid(
        self,
        relation: str,
        reference: str,
        target: str | None = None,
        half_width: float = 1.0,
        resolution: int = 161,
    ) -> FieldGrid:
        """The spatial potential field ``f(r, target, reference) * r(t, s)`` on a top-down grid.

        The reference is a box of its class's typical size (:meth:`typical_box`) at the origin,
        axis-aligned, on a table at z = 0; the viewer (:data:`pqsr.relations.fields.VIEWER`) stands
        at the user's side looking along +y. A target of its class's typical size and elevation is
        placed at every grid point; with ``target=None`` the fields of every class seen in
        training are summed (the paper's Fig. 2).

        Returns
        -------
        FieldGrid
            ``values`` of shape (resolution, resolution).
        """
        r = self.relation_index(relation)
        s = self.class_index(reference)
        extents, elevation = self.typical_box(reference)
        references = reference_at_origin(extents, elevation)
        targets = (
            [target]
            if target is not None
            else [c for c, n in zip(self.classes_, self.target_counts_, strict=True) if n > 0]
        )
        values = np.zeros((resolution, resolution))
        xs = np.zeros(resolution)
        for name in targets:
            t = self.class_index(name)
            xs, boxes = grid_targets(*self.typical_box(name), half_width, resolution)
            degree = compute_relations(
                boxes, VIEWER.rotation, self.relation_params_, [relation], references=references
            )[0, :, 0]
            values += self.f_[r, t, s] * degree.reshape(values.shape)
        return FieldGrid(xs, xs, values, extents)

    def _check_fitted(self) -> None:
        if not hasattr(self, "f_"):
            raise NotFittedError("this SpatialKnowledge is not fitted; call fit() or load() first")

    def value(self, relation: str, target: str, reference: str) -> float:
        """``f(relation, target class, reference class)``."""
        self._check_fitted()
        return float(
            self.f_[
                self._index(self.relation_names_, relation, "relation"),
                self._index(self.classes_, target, "class"),
                self._index(self.classes_, reference, "class"),
            ]
        )

    def class_index(self, name: str) -> int:
        """Position of a class in ``classes_``; an unknown class is a ValueError."""
        self._check_fitted()
        return self._index(self.classes_, name, "class")

    def relation_index(self, name: str) -> int:
        """Position of a relation in ``relation_names_``."""
        self._check_fitted()
        return self._index(self.relation_names_, name, "relation")

    @staticmethod
    def _index(names: Sequence[str], name: str, what: str) -> int:
        try:
            return list(names).index(name)
        except ValueError:
            raise ValueError(f"unknown {what} {name!r}; known: {list(names)}") from None

    # -- field intensity and re-ranking ---------------------------------------------------

    def relation_values(self, scene: Scene, viewpoint: Viewpoint | None = None) -> np.ndarray:
        """Relation values of a scene with this knowledge's relations and parameters.

        Returns
        -------
        ndarray of shape (R, k, k)
        """
        self._check_fitted()
        view = scene.viewpoint if viewpoint is None else viewpoint
        return compute_relations(
            Boxes.of(scene), view.rotation, self.relation_params_, self.relation_names_
        )

    def field_intensity(
        self, scene: Scene, probabilities: np.ndarray, viewpoint: Viewpoint | None = None
    ) -> np.ndarray:
        """Field intensity ``FI[t, k]`` of each object of ``scene`` for each class.

        Parameters
        ----------
        scene : Scene
        probabilities : array_like of shape (k, C)
            Perceived distributions, columns in ``classes_`` order (rows are normalised).
        viewpoint : Viewpoint, optional

        Returns
        -------
        ndarray of shape (k, C)
        """
        self._check_fitted()
        P = check_probabilities(probabilities, len(scene), len(self.classes_))
        return self._field_intensity(scene, P, viewpoint)

    def _field_intensity(
        self, scene: Scene, P: np.ndarray, viewpoint: Viewpoint | None = None
    ) -> np.ndarray:
        """:meth:`field_intensity` of probabilities already checked (rows sum to 1)."""
        view = scene.viewpoint if viewpoint is None else viewpoint
        expected = weighted_relations(
            Boxes.of(scene),
            view.rotation,
            reference_distribution(P, self.reference),
            self.relation_params_,
            self.relation_names_,
        )
        return field_intensity_from_expected(expected, self.f_)

    def scores(
        self, scene: Scene, probabilities: np.ndarray, viewpoint: Viewpoint | None = None
    ) -> np.ndarray:
        """Unnormalised re-ranked scores ``P * FI`` (with the floor), as in Table 3.

        Returns
        -------
        ndarray of shape (k, C)
        """
        P = check_probabilities(probabilities, len(scene), len(self._fitted_classes()))
        return self._scores(scene, P, viewpoint)

    def _scores(self, scene: Scene, P: np.ndarray, viewpoint: Viewpoint | None) -> np.ndarray:
        """:meth:`scores` of probabilities already checked."""
        return rerank_scores(P, self._field_intensity(scene, P, viewpoint), self.fi_floor)

    context_name: ClassVar[str] = "field_intensity"
    """What :meth:`context` gives, as ``pqsr rerank``'s document names it."""
    source_name: ClassVar[str] = "knowledge"
    """What this is, as ``pqsr rerank``'s document names its file."""

    def context(self, scene: Scene, probabilities: np.ndarray) -> np.ndarray:
        """The context term that :meth:`rerank` multiplies in: the field intensity, (k, C)."""
        return self.field_intensity(scene, probabilities)

    def rerank(
        self, scene: Scene, probabilities: np.ndarray, viewpoint: Viewpoint | None = None
    ) -> np.ndarray:
        """Re-ranked class distributions; rows sum to 1.

        An object without context keeps its perception distribution.

        Returns
        -------
        ndarray of shape (k, C)
        """
        P = check_probabilities(probabilities, len(scene), len(self._fitted_classes()))
        return normalise_scores(self._scores(scene, P, viewpoint), P)

    def _fitted_classes(self) -> tuple[str, ...]:
        self._check_fitted()
        return self.classes_

    # -- files ----------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The knowledge as a JSON-ready mapping (the file format, version 1)."""
        self._check_fitted()
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "pqsr_version": __version__,
            "classes": list(self.classes_),
            "relations": list(self.relation_names_),
            "relation_params": self.relation_params_.to_dict(),
            "denominator": self.denominator,
            "smoothing": float(self.smoothing),
            "reference": self.reference,
            "fi_floor": float(self.fi_floor),
            "n_scenes": int(self.n_scenes_),
            "target_counts": self.target_counts_.tolist(),
            "pair_counts": self.pair_counts_.tolist(),
            "size_sums": self.size_sums_.tolist(),
            "elevation_sums": self.elevation_sums_.tolist(),
            "sums": {name: self.sums_[r].tolist() for r, name in enumerate(self.relation_names_)},
            "f": {name: self.f_[r].tolist() for r, name in enumerate(self.relation_names_)},
        }

    def save(self, path: str | Path) -> None:
        """Write the knowledge to a human-readable JSON file (atomically)."""
        write_text_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> SpatialKnowledge:
        """Read knowledge written by :meth:`save`.

        Raises
        ------
        KnowledgeFileError
            If the file is missing, not JSON, of another format or version, or inconsistent
            (shapes, unknown relations, invalid parameters, ``f`` not matching the sums).
        """
        path = Path(path)
        return cls.from_dict(read_json(path, KnowledgeFileError), path)

    @classmethod
    def from_dict(cls, data: object, path: str | Path = "<knowledge>") -> SpatialKnowledge:
        """Rebuild from :meth:`to_dict` output, checking everything (see :meth:`load`)."""

        def fail(problem: str) -> KnowledgeFileError:
            return KnowledgeFileError(path, problem)

        data = check_header(
            data, path, FORMAT_NAME, FORMAT_VERSION, "knowledge", "relearn it with `pqsr learn`"
        )
        required = (
            "classes",
            "relations",
            "relation_params",
            "denominator",
            "smoothing",
            "reference",
            "fi_floor",
            "n_scenes",
            "target_counts",
            "pair_counts",
            "size_sums",
            "elevation_sums",
            "sums",
            "f",
        )
        missing = [k for k in required if k not in data]
        if missing:
            raise fail(f"missing field(s) {missing}")
        classes, relations = data["classes"], data["relations"]
        if (
            not isinstance(classes, list)
            or not classes
            or not all(isinstance(c, str) for c in classes)
            or len(set(classes)) != len(classes)
        ):
            raise fail("'classes' must be a non-empty list of distinct names")
        if not isinstance(relations, list) or not all(isinstance(r, str) for r in relations):
            raise fail("'relations' must be a list of relation names")
        try:
            relations = check_relation_names(relations)
            params = RelationParams.from_dict(dict(data["relation_params"]))
            model = cls(
                classes=classes,
                relations=relations,
                relation_params=params,
                denominator=data["denominator"],
                smoothing=data["smoothing"],
                reference=data["reference"],
                fi_floor=data["fi_floor"],
            )
            model._check_params()
        except (TypeError, ValueError) as error:
            raise fail(str(error)) from None
        n_c = len(classes)

        def array(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
            try:
                out = np.array(value, dtype=float)
            except (TypeError, ValueError):
                raise fail(f"'{what}' must hold numbers") from None
            if out.shape != shape:
                raise fail(f"'{what}' has shape {out.shape}; expected {shape} for {n_c} classes")
            if not np.all(np.isfinite(out)) or np.any(out < 0) or np.any(out > MAX_SUM):
                raise fail(f"'{what}' must be numbers in [0, {MAX_SUM:g}]")
            if what.endswith("counts") and np.any(out != np.round(out)):
                raise fail(f"'{what}' must be whole numbers")
            return out

        def per_relation(value: object, what: str) -> np.ndarray:
            if not isinstance(value, dict) or list(value) != list(relations):
                raise fail(f"'{what}' must map each of {list(relations)} to a table, in order")
            return np.stack([array(value[r], (n_c, n_c), f"{what}.{r}") for r in relations])

        model.classes_ = tuple(classes)
        model.relation_names_ = relations
        model.relation_params_ = params
        model.target_counts_ = array(data["target_counts"], (n_c,), "target_counts")
        model.pair_counts_ = array(data["pair_counts"], (n_c, n_c), "pair_counts")
        model.size_sums_ = array(data["size_sums"], (n_c, 3), "size_sums")
        try:
            model.elevation_sums_ = np.array(data["elevation_sums"], dtype=float)
        except (TypeError, ValueError):
            raise fail("'elevation_sums' must hold numbers") from None
        if model.elevation_sums_.shape != (n_c,) or not np.all(
            np.abs(model.elevation_sums_) <= MAX_SUM
        ):
            raise fail(f"'elevation_sums' must be {n_c} numbers within +-{MAX_SUM:g}")
        model.sums_ = per_relation(data["sums"], "sums")
        if type(data["n_scenes"]) is not int or data["n_scenes"] < 0:
            raise fail("'n_scenes' must be a non-negative whole number")
        model.n_scenes_ = data["n_scenes"]
        stored = per_relation(data["f"], "f")
        model.f_ = model._smoothed()
        if not np.allclose(stored, model.f_, rtol=1e-9, atol=1e-12):
            raise fail("'f' does not match 'sums', the counts and 'smoothing' (edited by hand?)")
        model.f_ = stored
        return model


__all__ = ["FORMAT_VERSION", "RELATION_NAMES", "SpatialKnowledge"]
