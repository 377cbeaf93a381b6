"""``python -m tdct_model``: the ``tdct-model`` CLI."""

import sys

from .cli import main

if __name__ == "__main__":  # Dask's worker processes (spawn) import this module again
    sys.exit(main())
