"""``python -m ftc_service`` is ``ftc-service``."""
import sys

from .cli import main

sys.exit(main())
