"""``python -m patrol``: the same command line as the ``patrol`` script."""

import sys

from .cli import main

sys.exit(main())
