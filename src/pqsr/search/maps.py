"""Where to look: search maps over a table top, and how well they find things.

A robot that has to fetch a mug should look first where mugs stand relative to what it sees
(indirect object search). A *search map* gives, for a class, a probability for every cell of
a grid over the table top (:class:`SearchMap`); the models compute its scores
(:meth:`pqsr.models.base.SceneModel.where`), this module lays the grid, clears the cells other
objects stand on, normalises, finds the peaks, and scores a map against where the object really
was:

* the *search-area fraction* (:func:`search_area_fraction`): the share of the free table top
  searched, cells in order of decreasing density, before reaching the cell of the object's
  centre (ties count half);
* the log-density of the true position, per square metre.

Two baselines need no context: the uniform map over the free table, and a class's position
prior on the table (:class:`PositionPrior`, a Gaussian kernel density of where that class
stood on training tables, in the table frame).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from ..core.geometry import footprint_corners
from ..core.scene import TABLE_CLASS, Scene
from ..errors import ParameterError


@dataclass(frozen=True)
class SearchMap:
    """Where an object of a class is likely to be, over a table top.

    Attributes
    ----------
    class_name : str
    x : ndarray of shape (nx,)
        Cell centres along table x (the frame of the scene's objects).
    y : ndarray of shape (ny,)
    density : ndarray of shape (ny, nx)
        Probability of each cell; sums to 1 over the free table (occupied cells and cells off
        the table hold 0).
    free : ndarray of bool, shape (ny, nx)
        Cells over the table and not under another object.
    resolution : float
        Cell size, metres.
    """

    class_name: str
    x: np.ndarray
    y: np.ndarray
    density: np.ndarray
    free: np.ndarray
    resolution: float

    def peaks(self, n: int = 3, separation: float = 0.1) -> list[dict[str, Any]]:
        """The ``n`` highest cells at least ``separation`` metres apart: ``{"x", "y", "p"}``."""
        order = np.argsort(-self.density, axis=None, kind="stable")
        chosen: list[dict[str, Any]] = []
        gx, gy = np.meshgrid(self.x, self.y)
        for flat in order:
            if len(chosen) == n or self.density.flat[flat] <= 0:
                break
            x, y = float(gx.flat[flat]), float(gy.flat[flat])
            if all(np.hypot(x - c["x"], y - c["y"]) >= separation for c in chosen):
                chosen.append({"x": x, "y": y, "p": float(self.density.flat[flat])})
        return chosen

    def cell_of(self, point: Sequence[float] | np.ndarray) -> tuple[int, int] | None:
        """``(iy, ix)`` of the cell holding a point, None off the grid."""
        ix = int(np.floor((point[0] - self.x[0]) / self.resolution + 0.5))
        iy = int(np.floor((point[1] - self.y[0]) / self.resolution + 0.5))
        if 0 <= ix < len(self.x) and 0 <= iy < len(self.y):
            return iy, ix
        return None

    def to_dict(self, peaks: int = 3) -> dict[str, Any]:
        """JSON-ready: the grid, the density and the top peaks."""
        return {
            "class": self.class_name,
            "resolution": self.resolution,
            "x": self.x.tolist(),
            "y": self.y.tolist(),
            "density": self.density.tolist(),
            "peaks": self.peaks(peaks),
        }


@dataclass(frozen=True)
class TableGrid:
    """Cell centres over a scene's table top, and which cells are free.

    Attributes
    ----------
    x, y : ndarray
        Cell centres.
    free : ndarray of bool, shape (ny, nx)
    top : float
        Height of the table top.
    """

    x: np.ndarray
    y: np.ndarray
    free: np.ndarray
    top: float
    resolution: float = 0.02

    @property
    def points(self) -> np.ndarray:
        """The free cells' centres: ndarray of shape (n_free, 2), row-major."""
        gx, gy = np.meshgrid(self.x, self.y)
        return np.column_stack([gx[self.free], gy[self.free]])


MAX_CELLS = 4_000_000
"""A grid larger than this is refused (a 4 m table at 2 mm): memory stays bounded."""


def table_grid(scene: Scene, resolution: float = 0.02) -> TableGrid:
    """The grid over the scene's table (its first ``Table`` object; without one, the objects'
    bounding rectangle grown by 10 cm), cells under the other objects not free.

    Raises
    ------
    ValueError
        For a resolution that is not positive or would make the grid too large.
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise ParameterError(
            "resolution", f"must be a positive number of metres; got {resolution!r}"
        )
    tables = [o for o in scene.objects if o.label == TABLE_CLASS]
    others = [i for i, o in enumerate(scene.objects) if o.label != TABLE_CLASS]
    corners = footprint_corners(scene.centres, scene.rotations, scene.extents)
    if tables:
        table = tables[0]
        area = table.footprint
        top = float(table.centre[2] + table.extents[2] / 2)
        low, high = area.min(axis=0), area.max(axis=0)
    else:
        if not len(scene):
            raise ValueError("an empty scene has no table to search")
        area = None
        top = 0.0
        flat = corners.reshape(-1, 2)
        low, high = flat.min(axis=0) - 0.1, flat.max(axis=0) + 0.1
    cells = np.ceil((high - low) / resolution)
    if cells[0] * cells[1] > MAX_CELLS:
        raise ParameterError(
            "resolution", f"{resolution:g} m makes a grid of over {MAX_CELLS} cells over this table"
        )
    x = low[0] + resolution * (np.arange(int(cells[0])) + 0.5)
    y = low[1] + resolution * (np.arange(int(cells[1])) + 0.5)
    gx, gy = np.meshgrid(x, y)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    free = np.ones(len(points), dtype=bool) if area is None else _inside(points, area)
    for i in others:
        free &= ~_inside(points, corners[i])
    return TableGrid(x, y, free.reshape(gx.shape), top, float(resolution))


def _inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Points (n, 2) inside a convex polygon (4, 2), counter-clockwise."""
    inside = np.ones(len(points), dtype=bool)
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        inside &= edge[0] * (points[:, 1] - a[1]) - edge[1] * (points[:, 0] - a[0]) >= -1e-12
    return inside


def search_map(
    class_name: str, grid: TableGrid, scores: np.ndarray, resolution: float
) -> SearchMap:
    """A map from non-negative scores of the free cells (n_free,), normalised; all-zero scores
    give the uniform map."""
    scores = np.nan_to_num(np.maximum(np.asarray(scores, dtype=float), 0.0))
    total = scores.sum()
    values = scores / total if total > 0 else np.full(len(scores), 1.0 / max(len(scores), 1))
    density = np.zeros(grid.free.shape)
    density[grid.free] = values
    return SearchMap(class_name, grid.x, grid.y, density, grid.free, resolution)


def search_area_fraction(found: SearchMap, point: Sequence[float] | np.ndarray) -> float:
    """Share of the free table searched, densest cells first, until the cell holding
    ``point`` (ties half): 0 is found at once, 1 never (off the table, or under another
    object, counts 1)."""
    cell = found.cell_of(point)
    n_free = int(found.free.sum())
    if cell is None or not found.free[cell] or n_free == 0:
        return 1.0
    values = found.density[found.free]
    at = found.density[cell]
    return float((np.sum(values > at) + 0.5 * np.sum(values == at)) / n_free)


def log_density(found: SearchMap, point: Sequence[float] | np.ndarray) -> float:
    """``log`` of the map's density at ``point``, per square metre (-inf off the free table)."""
    cell = found.cell_of(point)
    if cell is None or found.density[cell] <= 0:
        return float("-inf")
    return float(np.log(found.density[cell] / found.resolution**2))


class PositionPrior:
    """Where each class stood on the training tables, as a Gaussian kernel density.

    Parameters
    ----------
    bandwidth : float, default 0.08
        Kernel width, metres.

    Attributes
    ----------
    positions_ : dict of class name to ndarray of shape (n, 2)
        Centres in the table frame.
    """

    def __init__(self, bandwidth: float = 0.08) -> None:
        self.bandwidth = bandwidth

    def fit(self, scenes: Sequence[Scene]) -> PositionPrior:
        """Collect every labelled object's centre (x, y)."""
        found: dict[str, list[np.ndarray]] = {}
        for scene in scenes:
            for obj in scene.objects:
                if obj.label is not None and obj.label != TABLE_CLASS:
                    found.setdefault(obj.label, []).append(obj.centre[:2])
        # To the millimetre, far below any kernel width: the model file stays small.
        self.positions_ = {k: np.round(np.array(v), 3) for k, v in found.items()}
        return self

    def scores(self, class_name: str, points: np.ndarray, resolution: float = 0.01) -> np.ndarray:
        """Density (per m²) at each point (n, 2), read from the kernel density sampled at
        ``resolution``; zeros for a class never seen."""
        seen = self.positions_.get(class_name)
        if seen is None or not len(seen):
            return np.zeros(len(points))
        cache = self.__dict__.setdefault("_images", {})
        key = (class_name, round(resolution, 6))
        if key not in cache:
            cache[key] = _DensityImage.of(seen, self.bandwidth, resolution)
        return cast("np.ndarray", cache[key].at(points))

    def where(self, scene: Scene, class_name: str, resolution: float = 0.02) -> SearchMap:
        """The prior's map over this scene's free table."""
        grid = table_grid(scene, resolution)
        scores = self.scores(class_name, grid.points, resolution)
        return search_map(class_name, grid, scores, resolution)


def uniform_map(scene: Scene, class_name: str, resolution: float = 0.02) -> SearchMap:
    """Every free cell alike."""
    grid = table_grid(scene, resolution)
    return search_map(class_name, grid, np.ones(int(grid.free.sum())), resolution)


EXPONENTS = (0.25, 0.5, 1.0)
"""Candidate exponents of the per-reference evidence in :class:`OffsetModel` (chosen on
training desks)."""
BANDWIDTHS = (None, 0.03, 0.05, 0.08)
"""Candidate kernel widths (metres; None: Scott's rule per class pair), chosen likewise."""
PRIOR_FLOOR = 0.05
"""Share of the position prior spread evenly over the table: nothing is impossible."""
MAX_OFFSETS = 400
"""Offsets kept per (target, reference) class pair (a seeded subsample beyond that)."""
FLOOR = 1e-3
"""Floor on each reference's offset density (per m²): one reference never rules a place out."""


class OffsetModel:
    """Where a class stands relative to the objects around it, learned from training tables.

    For a target class ``k`` and each object ``r`` present (class ``c``), a Gaussian kernel
    density of the offsets ``target - reference`` (table x, y) seen between a ``k`` and a ``c``
    in the training scenes; the map multiplies the class's position prior by each reference's
    density, each raised to ``exponent_`` (a tempered product: references of one desk are not
    independent witnesses); the prior keeps 5 % spread evenly over the table. The exponent
    (:data:`EXPONENTS`) and the kernel width (:data:`BANDWIDTHS`: one for all pairs, or Scott's
    rule per pair, at least 2 cm) are chosen by the log-density of the true positions of
    held-out training desks (two folds by desk, 40 objects each, on a 5 cm grid).

    Attributes
    ----------
    offsets_ : dict of (str, str) to ndarray of shape (n, 2)
    bandwidths_ : dict of (str, str) to float
    prior_ : PositionPrior
    exponent_ : float
    """

    def fit(self, scenes: Sequence[Scene], groups: Sequence[str] | None = None) -> OffsetModel:
        """Learn from labelled scenes (objects of other classes already left out)."""
        self.prior_ = PositionPrior().fit(scenes)
        self.offsets_, self.bandwidths_ = _offsets(scenes)
        self.exponent_ = 0.5
        if groups is not None and len(set(groups)) >= 2:
            self.exponent_, width = _choose(scenes, list(groups))
            if width is not None:
                self.bandwidths_ = dict.fromkeys(self.bandwidths_, width)
        return self

    def scores(
        self, scene: Scene, class_name: str, points: np.ndarray, resolution: float = 0.02
    ) -> np.ndarray:
        """Unnormalised density of ``class_name`` at each point (n, 2) given ``scene``.

        The kernel densities are read from images at ``resolution`` (histograms of the
        offsets smoothed by the kernel, made once per class pair and resolution), so a map
        costs one look-up per cell and reference.
        """
        prior = self.prior_.scores(class_name, points, resolution)
        total = prior.sum()
        even = PRIOR_FLOOR / max(len(points), 1)
        prior = (1 - PRIOR_FLOOR) * prior / total + even if total > 0 else np.full(len(prior), even)
        logs = np.log(prior)
        for obj in scene.objects:
            if obj.label is None or obj.label == TABLE_CLASS:
                continue
            image = self._image((class_name, str(obj.label)), resolution)
            if image is not None:
                logs += self.exponent_ * np.log(image.at(points - obj.centre[:2]) + FLOOR)
        return cast("np.ndarray", np.exp(logs - logs.max()) if len(logs) else logs)

    def _image(self, pair: tuple[str, str], resolution: float) -> _DensityImage | None:
        cache = self.__dict__.setdefault("_images", {})
        key = (pair, round(resolution, 6))
        if key not in cache:
            data = self.offsets_.get(pair)
            cache[key] = (
                None if data is None else _DensityImage.of(data, self.bandwidths_[pair], resolution)
            )
        return cast("_DensityImage | None", cache[key])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "exponent": self.exponent_,
            "prior_bandwidth": self.prior_.bandwidth,
            "positions": {c: v.tolist() for c, v in self.prior_.positions_.items()},
            "offsets": [
                {
                    "target": t,
                    "reference": r,
                    "bandwidth": self.bandwidths_[(t, r)],
                    "offsets": v.tolist(),
                }
                for (t, r), v in self.offsets_.items()
            ],
        }

    @classmethod
    def from_dict(cls, data: object) -> OffsetModel:
        """Rebuild from :meth:`to_dict` output; a ValueError says what is wrong."""
        if not isinstance(data, dict):
            raise ValueError("the search model must be a mapping")
        model = cls()
        model.exponent_ = float(data["exponent"])
        if not 0 < model.exponent_ <= 10:
            raise ValueError("the search model's exponent must be in (0, 10]")
        bandwidth = float(data["prior_bandwidth"])
        if not 1e-4 <= bandwidth <= 10:
            raise ValueError("the search model's prior_bandwidth must be in [1e-4, 10] m")
        model.prior_ = PositionPrior(bandwidth)
        model.prior_.positions_ = {str(c): _points(v) for c, v in data["positions"].items()}
        model.offsets_, model.bandwidths_ = {}, {}
        for entry in data["offsets"]:
            pair = (str(entry["target"]), str(entry["reference"]))
            model.offsets_[pair] = _points(entry["offsets"])
            model.bandwidths_[pair] = float(entry["bandwidth"])
            if not 1e-4 <= model.bandwidths_[pair] <= 10:
                raise ValueError("search bandwidths must be in [1e-4, 10] m")
        return model


@dataclass(frozen=True)
class _DensityImage:
    """A kernel density sampled on a square grid of offsets (cell centres ``low + i * step``)."""

    low: float
    step: float
    values: np.ndarray

    @classmethod
    def of(cls, data: np.ndarray, bandwidth: float, step: float) -> _DensityImage:
        from scipy.ndimage import gaussian_filter

        reach = float(min(np.abs(data).max() + 4 * bandwidth, 4.0))
        cells = int(np.ceil(2 * reach / step)) + 1
        low = -reach
        index = np.floor((data - low) / step + 0.5).astype(int)
        keep = np.all((index >= 0) & (index < cells), axis=1)
        counts = np.zeros((cells, cells))
        np.add.at(counts, (index[keep, 1], index[keep, 0]), 1.0)
        smooth = gaussian_filter(counts, bandwidth / step, mode="constant")
        return cls(low, step, smooth / (len(data) * step * step))

    def at(self, offsets: np.ndarray) -> np.ndarray:
        """The density at each offset (n, 2); 0 outside the image."""
        index = np.floor((offsets - self.low) / self.step + 0.5).astype(int)
        size = self.values.shape[0]
        inside = np.all((index >= 0) & (index < size), axis=1)
        out = np.zeros(len(offsets))
        out[inside] = self.values[index[inside, 1], index[inside, 0]]
        return out


def _points(value: object) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(-1, 2)
    if not np.all(np.abs(array) <= 1e4):  # metres on a table; NaN fails too
        raise ValueError("search positions must be finite, within 10 km")
    return array


def _offsets(
    scenes: Sequence[Scene],
) -> tuple[dict[tuple[str, str], np.ndarray], dict[tuple[str, str], float]]:
    found: dict[tuple[str, str], list[np.ndarray]] = {}
    for scene in scenes:
        labelled = [o for o in scene.objects if o.label is not None and o.label != TABLE_CLASS]
        for target in labelled:
            for reference in labelled:
                if reference is not target:
                    found.setdefault((str(target.label), str(reference.label)), []).append(
                        target.centre[:2] - reference.centre[:2]
                    )
    offsets, bandwidths = {}, {}
    rng = np.random.default_rng(0)
    for pair, values in sorted(found.items()):
        data = np.round(np.array(values), 3)  # millimetres, as the positions
        if len(data) > MAX_OFFSETS:
            data = data[np.sort(rng.choice(len(data), MAX_OFFSETS, replace=False))]
        spread = float(np.sqrt(np.mean(np.var(data, axis=0)))) if len(data) > 1 else 0.05
        offsets[pair] = data
        bandwidths[pair] = max(0.02, spread * len(data) ** (-1 / 6))  # Scott's rule in 2-D
    return offsets, bandwidths


def _choose(
    scenes: Sequence[Scene], groups: Sequence[str], per_fold: int = 40
) -> tuple[float, float | None]:
    """``(exponent, bandwidth)`` with the largest held-out log-density (see OffsetModel)."""
    desks = sorted(set(groups))
    halves = [set(desks[0::2]), set(desks[1::2])]
    candidates = [(e, b) for b in BANDWIDTHS for e in EXPONENTS]
    totals = dict.fromkeys(candidates, 0.0)
    rng = np.random.default_rng(0)
    for held in halves:
        train = [s for s, g in zip(scenes, groups, strict=True) if g not in held]
        test = [s for s, g in zip(scenes, groups, strict=True) if g in held]
        if not train or not test:
            continue
        prior = PositionPrior().fit(train)
        offsets, scott = _offsets(train)
        inner = {}
        for width in BANDWIDTHS:
            model = OffsetModel()
            model.prior_, model.offsets_ = prior, offsets
            model.bandwidths_ = scott if width is None else dict.fromkeys(scott, width)
            inner[width] = model
        cases = [
            (s, i)
            for s in test
            for i, o in enumerate(s.objects)
            if o.label is not None and o.label != TABLE_CLASS
        ]
        if len(cases) > per_fold:
            cases = [cases[j] for j in np.sort(rng.choice(len(cases), per_fold, replace=False))]
        for scene, i in cases:
            target = scene.objects[i]
            rest = scene.replace(objects=[o for j, o in enumerate(scene.objects) if j != i])
            grid = table_grid(rest, 0.05)
            for exponent, width in candidates:
                model = inner[width]
                model.exponent_ = exponent
                scores = model.scores(rest, str(target.label), grid.points, 0.05)
                value = log_density(
                    search_map(str(target.label), grid, scores, 0.05), target.centre
                )
                totals[(exponent, width)] += max(value, np.log(1e-4))
    best = max(candidates, key=lambda c: (totals[c], -c[0]))
    return best[0], best[1]
