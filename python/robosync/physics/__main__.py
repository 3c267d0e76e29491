"""``python -m robosync.physics``: the ``robosync-physics`` process."""

import sys

from .process import main

sys.exit(main())
