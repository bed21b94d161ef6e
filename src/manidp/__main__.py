"""`python -m manidp ...` is the `manidp` command (also what `accelerate launch -m manidp train` runs)."""

import sys

from manidp.cli import main

sys.exit(main())
