"""Allows ``python -m gsvloc``."""

import sys

from gsvloc.cli import main

sys.exit(main())
