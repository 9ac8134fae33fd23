"""The ``pqsr`` command line: each command parses its options, calls one library function and
prints. :func:`main` is the console script's entry point."""

from .application import main
from .common import app

__all__ = ["app", "main"]
