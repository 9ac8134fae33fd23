"""The ``pqsr`` command line: each command parses its options, calls one library function and
prints. :func:`main` is the console script's entry point."""

from .application import app, main

__all__ = ["app", "main"]
