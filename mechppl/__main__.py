"""``python -m mechppl``: the ``mechppl`` command line (:mod:`mechppl.cli`)."""

import sys

from mechppl.cli import main

sys.exit(main())
