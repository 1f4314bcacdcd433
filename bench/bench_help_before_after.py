"""``spectralc --help`` before and after the lazy imports, interleaved in one run, next to bare Python.

    git archive 18e7f56 | tar -x -C /tmp/cli_old     # the tree before the lazy imports
    python bench/bench_help_before_after.py /tmp/cli_old --repeats 9
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old_tree", help="a checkout of the code before the change")
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    cases = (("bare python -c pass", [sys.executable, "-c", "pass"], None),
             ("spectralc --help, before", [sys.executable, "-m", "spectralc", "--help"], args.old_tree),
             ("spectralc --help, after", [sys.executable, "-m", "spectralc", "--help"], str(ROOT)))
    times = {label: [] for label, _, _ in cases}
    for _ in range(args.repeats):
        for label, cmd, path in cases:  # interleaved, so that the machine's load hits all alike
            env = dict(os.environ, **({"PYTHONPATH": path} if path else {}))
            t = time.perf_counter()
            subprocess.run(cmd, env=env, capture_output=True, cwd="/tmp")
            times[label].append(time.perf_counter() - t)
    for label, values in times.items():
        print(f"| {label} | {statistics.median(values):.3f} | {min(values):.3f} | {max(values):.3f} |")


if __name__ == "__main__":
    main()
