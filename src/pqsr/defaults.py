"""Defaults that the library and the command line share, in a module that imports nothing.

The command line builds its ``--help`` from these without importing numpy, SciPy or
scikit-learn; the library modules that use them import them from here, so there is one value.
"""

DEFAULT_GROUP = r"^([^_]+)"
"""Default desk pattern: the first token of the scene id (``David_Table_131028_Aft_seg``)."""

DEFAULT_NOISE = 0.01
"""Standard deviation of the sensor noise on box extents and heights, metres."""

MAX_NOISE = 1.0
"""The largest box noise taken, metres: beyond a desk's size, no box is left to read (and
1e300 would make the features infinite)."""

DEFAULT_MODEL = "learned"
"""The model ``pqsr train`` fits unless told otherwise."""

UNKNOWN_QUANTILE = 0.01
"""Share of known objects the Unknown threshold may reject."""

DEMO_ANNOTATED = 200
"""Desks annotated with boxes (two scenes an owner) that ``pqsr demo``'s context learns from."""

DEMO_CLASS_SETS = ("paper", "many")
"""``pqsr demo --classes``: the paper's six, or those and the rest the simulator places."""
