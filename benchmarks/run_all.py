"""The whole benchmark: the problem suite, the scaling sweeps, the IK comparison and the README
performance section, into out/bench/ (the same as ``paintopt bench --all``).

Run: ``.venv/bin/python benchmarks/run_all.py [--repeats 5] [--write-readme README.md]``
(any ``paintopt bench`` option passes through). Takes many minutes: the 1M-ray scan and the
16,000-waypoint solve are in it.
"""

from __future__ import annotations

import sys

from paintopt.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "--all", *sys.argv[1:]]))
