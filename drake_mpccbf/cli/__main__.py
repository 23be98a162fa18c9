"""``python -m drake_mpccbf.cli``: the ``drake-mpccbf`` command."""

import sys

from drake_mpccbf.cli import main

sys.exit(main())
