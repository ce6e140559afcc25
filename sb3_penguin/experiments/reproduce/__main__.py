"""``python -m sb3_penguin.experiments.reproduce``: see :mod:`sb3_penguin.experiments.reproduce.cli`."""

import sys

from sb3_penguin.experiments.reproduce.cli import main

if __name__ == "__main__":
    sys.exit(main())
