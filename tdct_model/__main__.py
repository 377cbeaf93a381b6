"""``python -m tdct_model``: the ``tdct-model`` CLI."""

import sys

from .cli import main

sys.exit(main())
