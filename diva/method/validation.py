"""The one test that parameters of the method's estimators and settings pass to be numbers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_number(value: Any) -> bool:
    """A finite real number: an int or float (NumPy's too), not a bool (True is an int to
    Python, not a C or a margin to us), and small enough for a float (10**400 is not)."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False
