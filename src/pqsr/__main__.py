"""``python -m pqsr``: the command line, as the ``pqsr`` script runs it."""

from pqsr.cli.app import main

main()
