"""``python -m einexus`` is the ``einexus`` command."""

import sys

from einexus.cli import main

sys.exit(main())
