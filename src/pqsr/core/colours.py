"""The colours pictures, 3-D views and recording markers give segments and classes, in one
place so that a segment or a class looks the same in each."""

from __future__ import annotations

SEGMENT_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
    "#aec7e8",
)
"""Segment colours: matplotlib's tab10 without its red, which marks wrong labels."""

UNKNOWN_GREY = "#999999"
"""An Unknown object's colour."""

WRONG = "#d62728"
"""An object labelled wrong (tab10's red, kept out of :data:`SEGMENT_COLOURS`)."""
PUT_RIGHT = "#2ca02c"
"""An object context put right."""
UNCHANGED = "#222222"
"""An object neither wrong nor put right."""


def verdict_colour(wrong: bool, put_right: bool) -> str:
    """How a picture or a 3-D view marks an object: :data:`WRONG`, :data:`PUT_RIGHT` or
    :data:`UNCHANGED`."""
    return WRONG if wrong else PUT_RIGHT if put_right else UNCHANGED


def class_colour(name: str) -> tuple[float, float, float]:
    """A class's colour as RGB in [0, 1], the same in every frame and every run (one of
    :data:`SEGMENT_COLOURS` but their grey, which would read as Unknown).

    Examples
    --------
    >>> class_colour("Mug") == class_colour("Mug")
    True
    """
    import zlib

    palette = [c for c in SEGMENT_COLOURS if c != "#7f7f7f"]
    hex_colour = palette[zlib.crc32(name.encode()) % len(palette)]
    return rgb(hex_colour)


def rgb(hex_colour: str) -> tuple[float, float, float]:
    """``#rrggbb`` as RGB in [0, 1].

    Examples
    --------
    >>> rgb("#ff8000")
    (1.0, 0.5019607843137255, 0.0)
    """
    value = int(hex_colour.lstrip("#"), 16)
    return (value >> 16) / 255, (value >> 8 & 255) / 255, (value & 255) / 255
