"""``python -m experiments.avoidance``: the paper's experiment from the shell (see ``--help``)."""

import sys

from experiments.avoidance.cli import main

if __name__ == "__main__":
    sys.exit(main())
