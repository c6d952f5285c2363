"""How the report's tables show numbers: microseconds, percentages, ratios, intervals."""

from __future__ import annotations

import math

from .render import format_value


def _missing(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _pct(value: object) -> str:
    return "" if _missing(value) else f"{100 * float(value):.1f}%"


def _us(value: object) -> str:
    """Seconds shown in microseconds."""
    if _missing(value) or not math.isfinite(float(value)):
        return format_value(value)
    v = float(value) * 1e6
    return f"{v:.3g}" if v < 1000 else f"{v:,.0f}"


def _ci(low: object, high: object) -> str:
    """A bootstrap interval in microseconds, as [low, high]."""
    if _missing(low) or _missing(high):
        return ""
    return f"[{_us(low)}, {_us(high)}]"


def _sci(value: object) -> str:
    return "" if _missing(value) else f"{float(value):.2e}"


def _ratio(value: object) -> str:
    return "" if _missing(value) else f"{float(value):.2f}x"


def _exp(value: object) -> str:
    return "" if _missing(value) else f"{float(value):+.2f}"


def _int(value: object) -> str:
    return "" if _missing(value) else f"{float(value):.0f}"
