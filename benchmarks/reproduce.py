"""The repository's campaigns: ``coopac reproduce`` with the evidence kept in this repository.

    python benchmarks/reproduce.py run paper --cells sw:Hopper --workers 2   # = coopac reproduce run ... \\
                                                  #   --results benchmarks/results/mujoco
    python benchmarks/reproduce.py status paper --cells sw:Hopper --workers 2
    python benchmarks/reproduce.py collect paper --cells sw:Hopper

Everything else is ``coopac reproduce`` (``coopac reproduce --help``). Never run from CI: a campaign is hours
of CPU.
"""

import os
import sys

from coopac.cli import main

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "mujoco")

if __name__ == "__main__":
    argv = sys.argv[1:]
    if argv and argv[0] in ("run", "status", "collect") and "--results" not in argv:
        argv += ["--results", RESULTS]
    sys.exit(main(["reproduce", *argv]))
