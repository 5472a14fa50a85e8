"""The project's one error hierarchy: every exception aerosonde-ftc defines derives from
:class:`FtcError`, so ``except FtcError`` catches whatever the project raises on purpose and
lets a bug (a ``TypeError``, an ``IndexError``) through.

Each project error keeps the builtin base its callers catch as well (``ConfigError`` is a
``ValueError``, ``BusError`` a ``RuntimeError``, ...). This module is at the bottom of the
import graph (``config`` imports nothing of the project; tests/test_layering.py), so every
package may import it; tests/test_errors.py checks that every exception class in the tree
derives from it (it finds them in the source, so a new one cannot be missed).
"""
from __future__ import annotations

__all__ = ["FtcError"]


class FtcError(Exception):
    """Base of every exception aerosonde-ftc defines (module docstring); the message is one
    line for the user."""
