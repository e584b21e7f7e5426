"""`python -m moc` runs the moc command."""

import sys

from moc.cli import main

sys.exit(main())
