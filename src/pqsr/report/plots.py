"""Pictures: mean-score tables as heat maps, spatial potential fields (Fig. 2), labelled scenes.

Drawing only: every function takes arrays or the plain figures of :mod:`pqsr.report.figures` and
computes nothing a model knows. Matplotlib is imported inside each function (with the
non-interactive Agg backend), so that importing pqsr stays cheap. Every function writes a PNG
atomically and returns its path.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.colours import SEGMENT_COLOURS, verdict_colour
from ..core.geometry import footprint_corners
from ..core.scene import TABLE_CLASS, Scene
from ..io.atomic import write_bytes_atomic
from ..perception.segmented_cloud import TopView
from ..relations.fields import FieldGrid
from ..search.maps import SearchMap


@dataclass(frozen=True)
class FieldFigure:
    """One field to draw: its grid and how to label it."""

    name: str
    grid: FieldGrid
    title: str
    colour_label: str
    diverging: bool


@dataclass(frozen=True)
class SceneFigure:
    """A scene from above, each object with a caption; wrong ones marked.

    Attributes
    ----------
    scene : Scene
        The objects drawn, in the table frame; objects of class ``Table`` as outlines.
    captions : list of str
        One per object (empty for the table).
    wrong : list of bool
        One per object: is its label wrong.
    view : TopView or None
        The cloud's points from above, when the scene was segmented from one.
    note : str
        A sentence on what the picture shows.
    changed : list of bool, optional
        One per object: did context change its label (green where that put it right).
    details : list of str, optional
        One per object: what a 3-D view shows when the pointer is over it (its caption when
        not given).
    """

    scene: Scene
    captions: list[str]
    wrong: list[bool]
    view: TopView | None = None
    note: str = ""
    changed: list[bool] | None = None
    details: list[str] | None = None


def segmentation_figure(
    scene: Scene, view: TopView, names: Sequence[str] | None = None
) -> SceneFigure:
    """A segmented cloud: the table, every segment with its id (and a name, say its label)."""
    captions = [""] + [
        f"{obj.id}\n{_size(obj.extents)}" if names is None else f"{obj.id}\n{names[i]}"
        for i, obj in enumerate(scene.objects[1:])
    ]
    note = f"{len(scene) - 1} segments, top-down in the table frame"
    return SceneFigure(scene, captions, [False] * len(scene), view, note)


def _size(extents: np.ndarray) -> str:
    """A box's extents for a legend: ``0.26 x 0.33 x 0.05 m``."""
    return " x ".join(f"{v:.2f}" for v in extents) + " m"


def _marker_numbers(ids: Sequence[str]) -> list[str]:
    """What marks each listed object in a picture and its legend: the number its id ends
    with where every id is ``<name>_<k>`` with distinct ``k`` (a segment's ``segment_3`` is
    3, not the fourth), else its place in the list from 1."""
    tails = [i.rsplit("_", 1)[-1] for i in ids]
    if all(t.isdigit() for t in tails) and len(set(tails)) == len(tails):
        return tails
    return [str(n) for n in range(1, len(ids) + 1)]


def _spread(points: np.ndarray, gap: float, rounds: int = 60) -> np.ndarray:
    """Marker positions ``points`` (n, 2) pushed apart until no two are closer than ``gap``
    (or ``rounds`` pass): markers of boxes close together do not cover each other."""
    placed = np.array(points, dtype=float)
    angles = 2 * np.pi * np.arange(len(placed)) / max(len(placed), 1)
    placed += 1e-3 * gap * np.column_stack([np.cos(angles), np.sin(angles)])  # no exact ties
    for _ in range(rounds):
        delta = placed[:, None, :] - placed[None, :, :]
        distance = np.linalg.norm(delta, axis=2)
        np.fill_diagonal(distance, np.inf)
        close = distance < gap
        if not close.any():
            break
        away = np.where(close[..., None], delta / np.maximum(distance, 1e-12)[..., None], 0.0)
        step = np.where(close, gap - distance, 0.0)[..., None] / 2
        placed += (away * step).sum(axis=1)
    return placed


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(figure: Any, path: str | Path) -> Path:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    _pyplot().close(figure)
    write_bytes_atomic(path, buffer.getvalue())
    return Path(path)


def plot_tables(
    tables: Sequence[np.ndarray],
    classes: Sequence[str],
    path: str | Path,
    titles: Sequence[str] = ("Perception (Table 2)", "Re-ranked (Table 3)"),
) -> Path:
    """Mean-score tables side by side, rows predicted and columns true classes.

    Each cell shows its value; colours are scaled per column (true class) to the column's
    largest value, so a dark diagonal means every class scores highest on its own row.

    Parameters
    ----------
    tables : sequence of ndarray of shape (C, C)
    classes : sequence of str
    path : path of the PNG to write
    titles : sequence of str
    """
    plt = _pyplot()
    n = len(classes)
    figure, axes = plt.subplots(
        1, len(tables), figsize=(0.9 * n * len(tables) + 2, 0.8 * n + 1.6), squeeze=False
    )
    for ax, table, title in zip(axes[0], tables, titles, strict=True):
        table = np.asarray(table, dtype=float)
        # A class with no objects among those scored has a column of NaN (no mean).
        finite = np.where(np.isnan(table), -np.inf, table)
        peak = np.max(finite, axis=0, keepdims=True) if table.size else finite
        scaled = np.divide(table, peak, out=np.zeros_like(table), where=peak > 0)
        image = ax.imshow(np.nan_to_num(scaled), cmap="Blues", vmin=0, vmax=1)
        small = np.nanmax(np.abs(table)) < 0.01 if np.isfinite(table).any() else False
        for i in range(n):
            for j in range(n):
                value = table[i, j]
                text = "" if np.isnan(value) else (f"{value:.2e}" if small else f"{value:.3f}")
                colour = "white" if scaled[i, j] > 0.6 else "black"
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color=colour)
        ax.set_xticks(range(n), classes, rotation=45, ha="right")
        ax.set_yticks(range(n), classes)
        ax.set_xlabel("true class")
        ax.set_ylabel("predicted class")
        ax.set_title(title)
        figure.colorbar(
            image, ax=ax, fraction=0.046, pad=0.04, label="share of the column's highest value"
        )
    figure.suptitle(
        "Rows: predicted class; columns: true class. Each column is coloured to its "
        "own highest value: a dark diagonal means every class scores highest as "
        "itself.",
        fontsize=9,
    )
    figure.tight_layout()
    return _save(figure, path)


def plot_field(
    figure_or_grid: FieldFigure | FieldGrid,
    path: str | Path,
    title: str = "",
    colour_label: str = "",
    diverging: bool = False,
) -> Path:
    """Draw a field top-down around its reference, as the paper's Fig. 2.

    Parameters
    ----------
    figure_or_grid : FieldFigure or FieldGrid
        A field figure (its title, colour label and scale are used) or a bare grid.
    path : path of the PNG
    title, colour_label : str
        For a bare grid.
    diverging : bool
        For a bare grid: a red-blue scale symmetric about 0 (signed evidence) rather than
        magma from 0.
    """
    if isinstance(figure_or_grid, FieldFigure):
        grid = figure_or_grid.grid
        title, colour_label = figure_or_grid.title, figure_or_grid.colour_label
        diverging = figure_or_grid.diverging
    else:
        grid = figure_or_grid
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    xs, ys, field = grid.x, grid.y, grid.values
    extents = grid.reference_extents
    half_width = float(xs[-1])
    figure, ax = plt.subplots(figsize=(5.6, 4.8))
    if diverging:
        # Scale on the field around the reference: on and above live inside its footprint and
        # their large weights would wash out the rest (they saturate there instead).
        gx, gy = np.meshgrid(xs, ys)
        around = (np.abs(gx) > extents[0] / 2) | (np.abs(gy) > extents[1] / 2)
        values = np.abs(field[around]) if around.any() else np.abs(field)
        bound = max(float(values.max()), 1e-12)
        limits = {"cmap": "RdBu_r", "vmin": -bound, "vmax": bound}
    else:
        limits = {"cmap": "magma", "vmin": 0.0, "vmax": max(float(field.max()), 1e-12)}
    image = ax.imshow(field, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), **limits)
    ax.add_patch(
        Rectangle(
            (-extents[0] / 2, -extents[1] / 2),
            extents[0],
            extents[1],
            fill=False,
            edgecolor="cyan",
            linewidth=1.5,
        )
    )
    from matplotlib import patheffects

    outlined = [patheffects.withStroke(linewidth=2.5, foreground="white")]
    ax.annotate(  # black outlined in white: readable on the palest and the darkest cells
        "viewer",
        xy=(0, -half_width * 0.78),
        xytext=(0, -half_width * 0.97),
        color="black",
        ha="center",
        path_effects=outlined,
        arrowprops={"arrowstyle": "->", "color": "black", "path_effects": outlined},
    )
    ax.set_title("\n".join(textwrap.wrap(title, 52)), fontsize=10)  # clear of the colour bar
    ax.set_xlabel("x: viewer's right (m)")
    ax.set_ylabel("y: away from the viewer (m)")
    figure.colorbar(image, ax=ax, label=colour_label)
    return _save(figure, path)


def plot_scene(scene_figure: SceneFigure, path: str | Path) -> Path:
    """Top-down view of a scene: the table, every box numbered, a list of the captions.

    The cloud's points over the table (if any) are drawn beneath, coloured by segment, the
    table and noise grey. Each object's box carries its number; the list beside the picture
    gives its caption, so that no two captions overlap. Wrong objects are red, in both; objects
    whose label context changed to the right one are green.
    """
    plt = _pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Polygon

    scene = scene_figure.scene
    listed = [i for i, caption in enumerate(scene_figure.captions) if caption]
    figure, (ax, legend) = plt.subplots(
        1, 2, figsize=(10.5, 5.5), gridspec_kw={"width_ratios": [2.3, 1.0]}
    )
    corners = footprint_corners(scene.centres, scene.rotations, scene.extents)
    tables = [i for i, o in enumerate(scene.objects) if o.label == TABLE_CLASS]
    flat = (corners[tables] if tables else corners).reshape(-1, 2)
    low, high = flat.min(axis=0) - 0.05, flat.max(axis=0) + 0.05
    view = scene_figure.view
    if view is not None:
        inside = np.all((view.points >= low) & (view.points <= high), axis=1)
        points, segments = view.points[inside], view.segments[inside]
        background = segments < 0
        ax.scatter(*points[background].T, s=0.3, c="0.82", linewidths=0)
        ax.scatter(
            *points[~background].T,
            s=0.5,
            c=segments[~background] % len(SEGMENT_COLOURS),
            cmap=ListedColormap(SEGMENT_COLOURS),
            vmin=0,
            vmax=len(SEGMENT_COLOURS) - 1,
            linewidths=0,
        )
    lines: list[tuple[str, str]] = []
    changed = scene_figure.changed or [False] * len(scene.objects)

    def colour_of(i: int) -> str:
        return verdict_colour(bool(scene_figure.wrong[i]), bool(changed[i]))

    numbers = _marker_numbers([scene.objects[i].id for i in listed])
    centres = np.array([scene.objects[i].centre[:2] for i in listed]).reshape(-1, 2)
    gap = 0.045 * float(max(high - low))
    marks = _spread(centres, gap)
    for number, i, centre, mark in zip(numbers, listed, centres, marks, strict=True):
        obj = scene.objects[i]
        colour = colour_of(i)
        if np.linalg.norm(mark - centre) > 0.1 * gap:  # moved off its box: a leader line
            ax.plot(*np.column_stack([centre, mark]), color=colour, linewidth=0.6)
        ax.text(
            *mark,
            number,
            fontsize=8,
            ha="center",
            va="center",
            color=colour,
            fontweight="bold",
            bbox={
                "boxstyle": "circle,pad=0.15",
                "fc": "white",
                "ec": colour,
                "lw": 0.8,
                "alpha": 0.85,
            },
        )
        parts = scene_figure.captions[i].split("\n")
        rest = "; ".join(p for p in parts[1:] if p)
        lines.append((f"{number}. {parts[0]}" + (f": {rest}" if rest else ""), colour))
    for i, (obj, outline) in enumerate(zip(scene.objects, corners, strict=True)):
        table = obj.label == TABLE_CLASS
        colour = "0.35" if table and colour_of(i) == "black" else colour_of(i)
        ax.add_patch(
            Polygon(
                outline, closed=True, fill=False, edgecolor=colour, linewidth=1.0 if table else 1.3
            )
        )
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_title(scene.id, fontsize=10)
    ax.set_xlabel("table x (m)")
    ax.set_ylabel("table y (m)")
    legend.axis("off")
    if lines and "->" in "".join(t for t, _ in lines):
        lines.insert(0, ("object: perceived -> re-ranked (true: the class, where wrong)", "0.3"))
    step = min(0.06, 0.95 / max(len(lines), 1))
    for row, (text, colour) in enumerate(lines):
        legend.text(
            0.0,
            0.98 - row * step,
            text,
            fontsize=7.5,
            color=colour,
            va="top",
            transform=legend.transAxes,
        )
    if scene_figure.note:
        figure.suptitle(scene_figure.note, fontsize=9)
    figure.tight_layout()
    return _save(figure, path)


def plot_search_map(
    found: SearchMap,
    scene: Scene,
    path: str | Path,
    truth: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """The table from above with its objects and the search map as a heat map; the true
    position (if known) as a hollow red square beneath the top peaks, numbered circles."""
    plt = _pyplot()
    from matplotlib.patches import Polygon

    figure, ax = plt.subplots(figsize=(8, 5))
    step = found.resolution
    extent = (
        found.x[0] - step / 2,
        found.x[-1] + step / 2,
        found.y[0] - step / 2,
        found.y[-1] + step / 2,
    )
    shown = np.where(found.free, found.density / max(found.density.max(), 1e-300), np.nan)
    colours = plt.get_cmap("viridis").with_extremes(bad="0.85")  # occupied, off the table
    image = ax.imshow(shown, origin="lower", extent=extent, cmap=colours, vmin=0, vmax=1)
    corners = footprint_corners(scene.centres, scene.rotations, scene.extents)
    for obj, outline in zip(scene.objects, corners, strict=True):
        table = obj.label == TABLE_CLASS
        ax.add_patch(
            Polygon(
                outline,
                closed=True,
                fill=False,
                linewidth=1.0 if table else 1.2,
                edgecolor="0.35" if table else "black",
            )
        )
        if not table and obj.label:
            ax.text(*obj.centre[:2], obj.label, fontsize=7, ha="center", va="center", color="black")
    if truth is not None:  # beneath the peaks, hollow: it never hides a peak's number
        ax.plot(
            truth[0], truth[1], "s", mfc="none", mec="red", ms=15, mew=2.0, zorder=3,
            label="true position",
        )  # fmt: skip
    for number, peak in enumerate(found.peaks(3), start=1):
        # Black on white in an orange ring: readable on every colour of the map.
        ax.text(
            peak["x"], peak["y"], str(number), color="black", fontsize=8, fontweight="bold",
            ha="center", va="center", zorder=4,
            bbox={"boxstyle": "circle,pad=0.2", "fc": "white", "ec": "orange", "lw": 1.8},
        )  # fmt: skip
    if truth is not None:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_title(
        title
        or f"Where to look for a {found.class_name} (1-3: the top three places; grey: occupied)",
        fontsize=10,
    )
    ax.set_xlabel("table x (m)")
    ax.set_ylabel("table y (m)")
    figure.colorbar(image, ax=ax, label="density, share of the highest")
    return _save(figure, path)


def plot_study(study: dict[str, Any], path: str | Path) -> Path:
    """Accuracy and log-loss of each model against training desks and box noise
    (:func:`pqsr.evaluation.model_study.model_study`'s result): a 2 x 2 figure; solid lines with
    context, dashed perception alone."""
    plt = _pyplot()
    figure, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex="col")
    colours = plt.get_cmap("tab10")
    for column, (key, label, scale) in enumerate(
        [("desks", "training desks", "log"), ("noise", "box noise (cm)", "log")]
    ):
        points = study[key]
        xs = np.array([float(x) for x in points]) * (100 if key == "noise" else 1)
        for row, figure_name in enumerate(("accuracy", "log_loss")):
            ax = axes[row, column]
            for m, model in enumerate(study["models"]):
                after = [points[x][model][f"{figure_name}_after"] for x in points]
                before = [points[x][model][f"{figure_name}_before"] for x in points]
                ax.plot(xs, after, "o-", color=colours(m), label=f"{model} (with context)")
                ax.plot(
                    xs,
                    before,
                    "x--",
                    color=colours(m),
                    alpha=0.5,
                    label=f"{model} (perception alone)",
                )
            if len(xs) > 1 and np.all(xs > 0):
                ax.set_xscale(scale)  # a log axis needs points, all above zero
            else:  # one point, or exact boxes (noise 0): a linear axis around them
                ax.set_xlim(xs.min() - 0.5, xs.max() + 0.5)
            ax.set_xticks(xs, [f"{x:g}" for x in xs])
            ax.minorticks_off()
            ax.set_ylabel("accuracy" if figure_name == "accuracy" else "log-loss")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel(label)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    figure.suptitle(
        f"Leave one desk out on {study['n_desks']} desks, "
        f"{len(study['classes'])} classes: fewer desks, noisier boxes"
    )
    return _save(figure, path)
