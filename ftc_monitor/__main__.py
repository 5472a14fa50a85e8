"""``python -m ftc_monitor`` is ``ftc-monitor``."""
import sys

from .monitor import main

sys.exit(main())
