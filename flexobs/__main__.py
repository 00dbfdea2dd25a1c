"""Entry point for ``python -m flexobs``: the same command line as the ``flexobs`` script."""

import sys

from flexobs.experiments.cli import main

if __name__ == "__main__":
    sys.exit(main())
