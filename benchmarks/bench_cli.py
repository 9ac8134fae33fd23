"""How long the command line takes to answer before it does any work.

Run: python benchmarks/bench_cli.py [--runs 9]

Times ``pqsr --help`` and ``pqsr detect --help`` as a user's shell runs them (a new Python
process each time), against a bare ``python -c pass``, and prints the medians: the difference
is what importing the command line and building its help costs. Python's bytecode cache is
written on a first run (as for a user; ``PYTHONDONTWRITEBYTECODE``, set on some machines,
would make every start compile pqsr's sources anew), then the timed runs read it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time


def _median_seconds(command: list[str], runs: int) -> float:
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=environment)
    times = []
    for _ in range(runs):
        began = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=environment)
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=9)
    args = parser.parse_args()
    bare = _median_seconds([sys.executable, "-c", "pass"], args.runs)
    for words in (["--help"], ["detect", "--help"]):
        seconds = _median_seconds([sys.executable, "-m", "pqsr", *words], args.runs)
        print(
            f"pqsr {' '.join(words)}: {seconds:.3f} s median of {args.runs} "
            f"(Python alone {bare:.3f} s, {seconds / bare:.1f}x; "
            f"the command line {seconds - bare:.3f} s)"
        )


if __name__ == "__main__":
    main()
