"""Pictures: mean-score tables as heat maps, spatial potential fields (Fig. 2), labelled scenes.

Matplotlib is imported inside each function (with the non-interactive Agg backend), so that
importing pqsr stays cheap. Every function writes a PNG atomically and returns its path.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .io.atomic import write_bytes_atomic
from .knowledge import SpatialKnowledge
from .relations import RELATION_NAMES, Boxes, compute_relations
from .scene import Scene, Viewpoint, yaw_rotation


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(figure, path: str | Path) -> Path:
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
        peak = np.nanmax(table, axis=0, keepdims=True)
        scaled = np.divide(table, peak, out=np.zeros_like(table), where=peak > 0)
        ax.imshow(np.nan_to_num(scaled), cmap="Blues", vmin=0, vmax=1)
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
    figure.tight_layout()
    return _save(figure, path)


def field_grid(
    knowledge: SpatialKnowledge,
    relation: str,
    reference: str,
    target: str | None = None,
    half_width: float = 1.0,
    resolution: int = 161,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The spatial potential field ``f(r, target, reference) * r(t, s)`` on a top-down grid.

    The reference is a box of its class's typical size (:meth:`SpatialKnowledge.typical_box`)
    at the origin, axis-aligned, on a table at z = 0; the viewer stands at the user's side
    (y = -1.5 m) looking along +y. A target of its class's typical size and elevation is placed
    at every grid point; with ``target=None`` the fields of every class seen in training are
    summed.

    Returns
    -------
    xs, ys : ndarray of shape (resolution,)
    field : ndarray of shape (resolution, resolution)
        ``field[iy, ix]``.
    """
    r = knowledge.relation_index(relation)
    s = knowledge.class_index(reference)
    references, viewer = _reference_at_origin(knowledge, reference)
    targets = [target] if target is not None else [
        c for c, n in zip(knowledge.classes_, knowledge.target_counts_, strict=True) if n > 0
    ]  # fmt: skip
    field = np.zeros((resolution, resolution))
    xs = np.linspace(-half_width, half_width, resolution)
    for name in targets:
        t = knowledge.class_index(name)
        _, _, boxes = _grid_targets(knowledge, name, half_width, resolution)
        values = compute_relations(
            boxes, viewer, knowledge.relation_params_, [relation], references=references
        )[0, :, 0]
        field += knowledge.f_[r, t, s] * values.reshape(field.shape)
    return xs, xs, field


def _reference_at_origin(knowledge: SpatialKnowledge, reference: str) -> tuple[Boxes, np.ndarray]:
    """A reference of its class's typical size at the origin, and the viewer at y = -1.5 m
    looking along +y (``R_viewer_world``)."""
    extents, elevation = knowledge.typical_box(reference)
    box = Boxes(np.array([[0.0, 0.0, elevation]]), yaw_rotation(0.0)[None], extents[None])
    return box, Viewpoint([0.0, -1.5, 1.3], [0.0, 1.0, -0.8]).rotation


def _grid_targets(
    knowledge: SpatialKnowledge, name: str, half_width: float, resolution: int
) -> tuple[np.ndarray, np.ndarray, Boxes]:
    xs = np.linspace(-half_width, half_width, resolution)
    gx, gy = np.meshgrid(xs, xs)
    extents, elevation = knowledge.typical_box(name)
    count = gx.size
    centres = np.column_stack([gx.ravel(), gy.ravel(), np.full(count, elevation)])
    boxes = Boxes(centres, np.broadcast_to(np.eye(3), (count, 3, 3)), np.tile(extents, (count, 1)))
    return xs, gx, boxes


def learned_field_grid(
    model,
    knowledge: SpatialKnowledge,
    reference: str,
    target: str,
    relation: str | None = None,
    half_width: float = 1.0,
    resolution: int = 161,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The field a fitted :class:`pqsr.models.LearnedModel` uses, on a top-down grid.

    At each grid point: how much a reference of class ``reference`` (typical size, at the origin)
    raises the logit of ``target`` above the mean logit of all classes, through one relation
    or (``relation=None``) all of them. Positive: the placement speaks for ``target``.

    Returns
    -------
    xs, ys : ndarray of shape (resolution,)
    field : ndarray of shape (resolution, resolution)
    """
    from .context import feature_names

    classes = list(model.classes)
    names = feature_names(classes)
    context = model.context_
    if context is None:
        raise ValueError("this model learned no context (fewer than min_desks training desks)")
    coef = context.coef_ / context.scale_[None, :]
    rows = {int(c): i for i, c in enumerate(context.classes_)}
    if classes.index(target) not in rows:
        raise ValueError(f"the model never saw a {target}")
    relative = coef[rows[classes.index(target)]] - coef.mean(axis=0)
    relations = [relation] if relation is not None else list(RELATION_NAMES)
    references, viewer = _reference_at_origin(knowledge, reference)
    xs, gx, boxes = _grid_targets(knowledge, target, half_width, resolution)
    values = compute_relations(boxes, viewer, model.relation_params, relations, references)
    field = np.zeros(gx.size)
    for r, name in enumerate(relations):
        field += relative[names.index(f"{name}(t, {reference})")] * values[r, :, 0]
    return xs, xs, field.reshape(gx.shape)


def plot_field(
    knowledge: SpatialKnowledge,
    relation: str,
    reference: str,
    path: str | Path,
    target: str | None = None,
    half_width: float = 1.0,
) -> Path:
    """Draw a spatial potential field as the paper's Fig. 2, top-down (see :func:`field_grid`)."""
    xs, ys, field = field_grid(knowledge, relation, reference, target, half_width)
    who = target if target is not None else "any class"
    return _draw_field(
        xs, ys, field, knowledge, reference, path, f"SPF {relation}({who}, {reference})",
        "f(r, target, reference) * r(t, s)", diverging=False,
    )  # fmt: skip


def plot_learned_field(
    model,
    knowledge: SpatialKnowledge,
    reference: str,
    target: str,
    path: str | Path,
    relation: str | None = None,
    half_width: float = 1.0,
) -> Path:
    """Draw the field a learned model uses (see :func:`learned_field_grid`)."""
    xs, ys, field = learned_field_grid(model, knowledge, reference, target, relation, half_width)
    how = relation if relation is not None else "all relations"
    return _draw_field(
        xs, ys, field, knowledge, reference, path,
        f"learned: a {reference} at the origin, evidence for {target} ({how})",
        f"logit of {target} minus mean logit", diverging=True,
    )  # fmt: skip


def _draw_field(xs, ys, field, knowledge, reference, path, title, label, diverging) -> Path:
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    half_width = float(xs[-1])
    figure, ax = plt.subplots(figsize=(5.6, 4.8))
    if diverging:
        # Scale on the field around the reference: on and above live inside its footprint and
        # their large weights would wash out the rest (they saturate there instead).
        extents, _ = knowledge.typical_box(reference)
        gx, gy = np.meshgrid(xs, ys)
        around = (np.abs(gx) > extents[0] / 2) | (np.abs(gy) > extents[1] / 2)
        values = np.abs(field[around]) if around.any() else np.abs(field)
        bound = max(float(values.max()), 1e-12)
        limits = {"cmap": "RdBu_r", "vmin": -bound, "vmax": bound}
    else:
        limits = {"cmap": "magma", "vmin": 0.0, "vmax": max(float(field.max()), 1e-12)}
    image = ax.imshow(field, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), **limits)
    extents, _ = knowledge.typical_box(reference)
    ax.add_patch(
        Rectangle(
            (-extents[0] / 2, -extents[1] / 2), extents[0], extents[1],
            fill=False, edgecolor="cyan", linewidth=1.5,
        )
    )  # fmt: skip
    ax.annotate(
        "viewer", xy=(0, -half_width * 0.78), xytext=(0, -half_width * 0.97), color="white",
        ha="center", arrowprops={"arrowstyle": "->", "color": "white"},
    )  # fmt: skip
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x: viewer's right (m)")
    ax.set_ylabel("y: away from the viewer (m)")
    figure.colorbar(image, ax=ax, label=label)
    return _save(figure, path)


def plot_scene(
    scene: Scene,
    path: str | Path,
    truth: Sequence[str | None] | None = None,
    before: Sequence[str] | None = None,
    after: Sequence[str] | None = None,
) -> Path:
    """Top-down view of a scene with each box and its labels; wrong labels in red.

    Parameters
    ----------
    scene : Scene
    path : path of the PNG
    truth, before, after : sequences of labels, one per object, optional
        True labels, perception's labels and re-ranked labels.
    """
    plt = _pyplot()
    from matplotlib.patches import Polygon

    figure, ax = plt.subplots(figsize=(8, 5.5))
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) / 2.0
    for i, obj in enumerate(scene.objects):
        outline = obj.centre[:2] + (corners * obj.extents[:2]) @ obj.rotation[:2, :2].T
        ax.add_patch(Polygon(outline, closed=True, fill=False, edgecolor="0.3"))
        if obj.extents[0] * obj.extents[1] >= 1.0:  # the table: no label over the scene
            continue
        true = truth[i] if truth is not None else obj.label
        lines = [(obj.id, "black")]
        for name, labels in (("perceived", before), ("re-ranked", after)):
            if labels is not None:
                wrong = true is not None and labels[i] != true
                lines.append((f"{name}: {labels[i]}", "red" if wrong else "green"))
        for row, (text, colour) in enumerate(lines):
            ax.annotate(
                text, xy=obj.centre[:2], xytext=(0, 4 - 8 * row + 4 * (len(lines) - 1)),
                textcoords="offset points", fontsize=6.5, ha="center", va="center", color=colour,
            )  # fmt: skip
    points = np.concatenate(
        [o.centre[:2] + (corners * o.extents[:2]) @ o.rotation[:2, :2].T for o in scene.objects]
    ) if len(scene) else np.zeros((1, 2))  # fmt: skip
    low, high = points.min(axis=0) - 0.1, points.max(axis=0) + 0.1
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_title(f"{scene.id} (red: a wrong label, green: right)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return _save(figure, path)


PAPER_FIELDS: tuple[tuple[str, str, str | None], ...] = (
    ("behind", "Monitor", None),
    ("near", "Keyboard", None),
    ("leftOf", "Table", None),
    ("on", "Keyboard", None),
    ("rightOf", "Keyboard", "Mouse"),
    ("leftOf", "Keyboard", "Mug"),
)
"""The fields of the paper's Fig. 2 (summed over targets), and two that separate mice and mugs."""

LEARNED_FIELDS: tuple[tuple[str, str], ...] = (
    ("Keyboard", "Mouse"),
    ("Keyboard", "Mug"),
    ("Keyboard", "Monitor"),
    ("Monitor", "Phone"),
)
"""(reference, target) pairs whose learned fields the report draws."""


def plot_segments(
    points_table: np.ndarray,
    labels: np.ndarray,
    scene: Scene,
    path: str | Path,
    names: Sequence[str] | None = None,
    wrong: Sequence[bool] | None = None,
) -> Path:
    """Top-down view of a segmented cloud: points coloured by segment, boxes drawn.

    Parameters
    ----------
    points_table : ndarray of shape (n, 3)
        The cloud in the table frame.
    labels : ndarray of int, shape (n,)
        Segment of each point, -1 for table and noise (drawn grey).
    scene : Scene
        The table first, then one object per segment, in segment order.
    names : sequence of str, optional
        A caption per segment (its class, say).
    wrong : sequence of bool, optional
        Segments whose caption is wrong, drawn red.
    """
    plt = _pyplot()
    from matplotlib.patches import Polygon

    figure, ax = plt.subplots(figsize=(8, 5.5))
    step = max(1, len(points_table) // 40000)
    shown, shown_labels = points_table[::step], labels[::step]
    background = shown_labels < 0
    ax.scatter(*shown[background, :2].T, s=0.3, c="0.8", linewidths=0)
    ax.scatter(*shown[~background, :2].T, s=0.5, c=shown_labels[~background] % 10,
               cmap="tab10", vmin=0, vmax=9, linewidths=0)  # fmt: skip
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) / 2.0
    for i, obj in enumerate(scene.objects[1:]):
        outline = obj.centre[:2] + (corners * obj.extents[:2]) @ obj.rotation[:2, :2].T
        bad = wrong is not None and wrong[i]
        ax.add_patch(Polygon(outline, closed=True, fill=False,
                             edgecolor="red" if bad else "black", linewidth=1.2))  # fmt: skip
        caption = obj.id if names is None else f"{obj.id}\n{names[i]}"
        ax.text(*obj.centre[:2], caption, fontsize=7, ha="center", va="center",
                color="red" if bad else "black")  # fmt: skip
    ax.set_aspect("equal")
    ax.set_title(f"{scene.id}: {len(scene) - 1} segments, top-down in the table frame")
    ax.set_xlabel("table x (m)")
    ax.set_ylabel("table y (m)")
    return _save(figure, path)
