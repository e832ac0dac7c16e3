"""``python -m granusph``: the command line of :mod:`granusph.cli`."""

import sys

from .cli import main

sys.exit(main())
