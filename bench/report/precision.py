"""Display precision that follows uncertainty: a mean over seeds is printed to the first significant
digit of its standard error, so a table never shows digits its seeds do not agree on."""

from __future__ import annotations

import math

MAX_DECIMALS = 3  # the paper's finest printed precision (Tables 1 and 4)


def standard_error(std: float, seeds: int) -> float:
    """The standard error of a mean over `seeds` seeds with spread `std` (NaN below two seeds)."""
    return std / math.sqrt(seeds) if seeds > 1 and math.isfinite(std) else math.nan


def decimals(se: float, fallback: int) -> int:
    """Decimals that keep the first significant digit of `se` (0 for an error of 1 or more, at most
    `MAX_DECIMALS`); `fallback`, the paper's precision, where the error is 0 or unknown (deterministic
    rows, a single seed)."""
    if not (math.isfinite(se) and se > 0):
        return fallback
    return min(MAX_DECIMALS, max(0, -math.floor(math.log10(se))))


def shown(value: float, digits: int) -> str:
    """`value` at `digits` decimals; "--" for NaN."""
    return f"{value:.{digits}f}" if math.isfinite(value) else "--"
