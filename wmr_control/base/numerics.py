"""Numerical checks shared by every layer."""

from __future__ import annotations

import math


def finite(*values: float) -> bool:
    """Whether every value is a finite number."""
    return all(math.isfinite(v) for v in values)
