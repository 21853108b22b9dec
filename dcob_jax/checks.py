"""Host-side checks of user input, run before anything is traced or simulated.

Each raises a ``ValueError`` whose message starts with the parameter's name and states the value
received and the allowed values or range, so a command-line tool can print it as one line.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

PRESETS = ("paper", "skyai")


def check_choice(name: str, value: Any, allowed: tuple) -> None:
    """``value`` must be one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name}: got {value!r}; allowed values are {', '.join(map(repr, allowed))}")


def check_range(name: str, value: Any, lo: float | None, hi: float | None, *,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite number in the interval [lo, hi] (either end open or absent); returns it as float."""
    if isinstance(value, bool):
        raise ValueError(f"{name}: got {value!r}; expected a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {value!r}; expected a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: got {value!r}; expected a finite number")
    bad = ((lo is not None and (v <= lo if lo_open else v < lo))
           or (hi is not None and (v >= hi if hi_open else v > hi)))
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        raise ValueError(f"{name}: got {value!r}; allowed range is {lb}{lo_s}, {hi_s}{rb}")
    return v


def check_int(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """An integer (not a bool) in [lo, hi]; returns it as int."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: got {value!r}; expected an integer")
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ValueError(f"{name}: got {value!r}; allowed range is {rng}")
    return int(value)


def check_positive_int(name: str, value: Any) -> int:
    """An integer ≥ 1; returns it as int."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: got {value!r}; expected a positive integer")
    return int(value)


def check_preset(preset: str) -> None:
    check_choice("preset", preset, PRESETS)


def check_intervals(name: str, intervals) -> None:
    """A non-empty tuple of positive numbers (DCOB's interval factors, eqs. 24 and 32)."""
    if not isinstance(intervals, tuple) or not intervals:
        raise ValueError(f"{name}: got {intervals!r}; expected a non-empty tuple of positive numbers")
    for g in intervals:
        check_range(name, g, 0.0, None, lo_open=True)


def renamed_keyword(new: str, new_value: Any, old: str, old_value: Any, default: Any = None) -> Any:
    """The value of keyword ``new`` where callers may still pass it under its deprecated name
    ``old`` (``old_value`` None: not passed): ``old_value`` with a DeprecationWarning, or
    ``new_value``; a ValueError if both were given (``new_value`` not its ``default``)."""
    if old_value is None:
        return new_value
    if new_value != default:
        raise ValueError(f"{old}: the deprecated name of {new}; got both, give {new} only")
    warnings.warn(f"{old}= is deprecated; use {new}= (the same value)", DeprecationWarning,
                  stacklevel=3)
    return old_value
