"""``python -m ftc_demo`` runs the demo (``./run-demo``)."""
import sys

from .demo import main

sys.exit(main())
