"""The root of toecan's exceptions: ``except ToecanError`` catches every error toecan raises on purpose.

Each toecan exception also keeps the built-in base its callers rely on
(``class CalibrationError(ToecanError, ValueError)``), as cantools'
``errors.Error`` and python-can's ``CanError`` do for theirs.
tests/test_errors.py holds every exception class in toecan to this.
"""

from __future__ import annotations

__all__ = ["ToecanError"]


class ToecanError(Exception):
    """Base of every exception toecan defines."""
