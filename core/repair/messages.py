"""Pieces of the repair findings' messages: points, counts and sample indices.

Points are printed in model units with 6 significant digits; a finding carries at most
``SAMPLES`` locations and ``INDICES`` input indices.
"""

from __future__ import annotations

import numpy as np

from ..unique import unique


#: sample locations per finding
SAMPLES = 3
#: sample indices per finding
INDICES = 6


def fmt(p):
    """A point as ``(x, y, z)`` with 6 significant digits."""
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


def plural(n, word, plural=None):
    """``"1 hole"``, ``"2 holes"`` (``plural``: the irregular plural)."""
    return f"{n} {word if n == 1 else (plural or word + 's')}"


def spread(k, n=SAMPLES):
    """Up to n indices spread over range(k) (first, middle, last...)."""
    if k <= n:
        return np.arange(k)
    return unique(np.linspace(0, k - 1, n).round().astype(np.int64))
