"""``python -m pqsr``: the command line, as the ``pqsr`` script runs it."""

from pqsr.cli import main

main()
