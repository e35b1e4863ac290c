"""``python -m waveman``: the same command as ``waveman``."""

import sys

from .cli import main

sys.exit(main())
