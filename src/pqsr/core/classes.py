"""Class names: instance suffixes, merges through a class map, the paper's class set."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from .scene import TABLE_CLASS

if TYPE_CHECKING:
    from .scene import Scene

PAPER_CLASSES: tuple[str, ...] = (TABLE_CLASS, "Keyboard", "Monitor", "Mouse", "Mug", "Phone")
"""The six classes of the paper's experiment (Section 5)."""

DEMO_MANY_CLASSES: tuple[str, ...] = (
    *PAPER_CLASSES,
    "Papers",
    "Book",
    "Bottle",
    "Glass",
    "Laptop",
    "Lamp",
)
"""The many-class variant of ``pqsr demo``: the paper's six and every other class the
simulator places (a glass beside the mug, papers and books as flat as a mobile)."""

DEFAULT_CLASS_MAP: dict[str, str] = {"Telephone": "Phone", "Mobile": "Phone"}
"""Merges applied unless a class map overrides them: KTH desks have both kinds of phone."""

_INSTANCE_SUFFIX = re.compile(r"_?\d+$")


def class_of(name: str, class_map: Mapping[str, str] | None = None) -> str:
    """The class of an annotated object name.

    A trailing instance suffix is stripped (``Monitor_1`` and ``Monitor2`` are ``Monitor``), an
    all-lower-case name is capitalised (``mouse1`` is ``Mouse``), and the class map is applied.

    Parameters
    ----------
    name : str
        The annotated name.
    class_map : mapping of str to str, optional
        Merges applied after stripping; it updates :data:`DEFAULT_CLASS_MAP`. To keep a
        default-merged name as it is, map it to itself (``{"Mobile": "Mobile"}``).

    Returns
    -------
    str

    Examples
    --------
    >>> class_of("Monitor_1"), class_of("mouse1"), class_of("Mobile"), class_of("Pencil_case")
    ('Monitor', 'Mouse', 'Phone', 'Pencil_case')
    """
    stripped = _INSTANCE_SUFFIX.sub("", name.strip()) or name.strip()
    if stripped.islower():
        stripped = stripped[:1].upper() + stripped[1:]
    merged = {**DEFAULT_CLASS_MAP, **(class_map or {})}
    return merged.get(stripped, stripped)


def choose_classes(
    scenes: Sequence[Scene], classes: Sequence[str] | str = "paper", min_count: int | None = None
) -> tuple[str, ...]:
    """The class set: ``"paper"``, ``"all"``, a list, or every class with ``min_count`` objects.

    ``min_count`` counts objects in ``scenes`` (pass the training scenes) and takes precedence;
    ``"all"`` is every class with an object there.

    Examples
    --------
    >>> choose_classes([], ["Mug", "Mouse"])
    ('Mug', 'Mouse')
    """
    if classes == "all" and min_count is None:
        min_count = 1
    if min_count is not None:
        if min_count < 1:
            raise ParameterError("min_count", f"must be at least 1; got {min_count}")
        labels, counts = np.unique(
            [o.label for s in scenes for o in s.objects if o.label is not None], return_counts=True
        )
        chosen = tuple(str(c) for c, n in zip(labels, counts, strict=True) if n >= min_count)
        if len(chosen) < 2:
            second = int(np.sort(counts)[-2]) if len(counts) > 1 else 0
            raise ParameterError(
                "min_count",
                f"{min_count} leaves {len(chosen)} of the {len(labels)} classes; at least two "
                f"need that many objects (the second most common has {second})",
            )
    elif isinstance(classes, str):
        if classes != "paper":
            raise ValueError(f"classes must be 'paper', 'all' or a list of names; got {classes!r}")
        chosen = PAPER_CLASSES
    else:
        chosen = tuple(classes)
        seen = {o.label for s in scenes for o in s.objects}
        unseen = [c for c in chosen if c not in seen]
        if scenes and unseen:  # a typo would otherwise be a class of zero objects
            known = ", ".join(sorted(str(c) for c in seen if c is not None))
            raise ParameterError(
                "classes",
                f"no object of class {', '.join(unseen)} in these scenes (classes: {known})",
            )
    if len(chosen) < 2 or len(set(chosen)) != len(chosen):
        raise ParameterError(
            "classes", f"need at least two distinct ones; got {', '.join(chosen) or 'none'}"
        )
    return chosen
