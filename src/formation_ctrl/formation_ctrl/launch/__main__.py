"""``python -m formation_ctrl.launch run|node ...`` (see :mod:`.cli`)."""

import sys

from .cli import main

sys.exit(main())
