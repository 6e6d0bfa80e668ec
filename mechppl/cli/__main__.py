"""``python -m mechppl.cli``: the ``mechppl`` command line, as ``python -m mechppl``."""

import sys

from mechppl.cli import main

sys.exit(main())
