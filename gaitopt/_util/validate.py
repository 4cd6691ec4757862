"""Validation of user-given values, in one place.

Every check raises :class:`ValueError` whose message starts with the field's
name and states the allowed range or kind, for example ``"duration: must be
> 0, got -1.0"``. Values of the wrong type are rejected, not coerced: a
string ``"1.0"`` or a bool is not a number, ``"no"`` or ``1`` is not a bool,
and a dict, a set or a string is not a list (a dict's keys would be used).
A wrong type raises :class:`WrongType`, a :class:`ValueError` that is also a
:class:`TypeError`, so that code catching either sees it.
"""

from __future__ import annotations

import math
import numbers
import reprlib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    "WrongType",
    "boolean",
    "check_depth",
    "choice",
    "integer",
    "interval",
    "is_number",
    "mapping_keys",
    "number",
    "positive",
    "positive_array",
    "sequence",
    "show",
]


class WrongType(ValueError, TypeError):
    """A value of the wrong type: a :class:`ValueError` (the house rule for user
    mistakes) that is also a :class:`TypeError`."""


_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6


def show(value: Any) -> str:
    """A short, safe ``repr`` of ``value`` for a message (bounded length and depth)."""
    try:
        text = _REPR.repr(value)
    except Exception:  # a broken __repr__, or one that recurses
        return f"<{type(value).__name__}>"
    return " ".join(text.split())  # one line (arrays print several)


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real number (Python or NumPy), excluding bools."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _range_text(
    lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, kind: str = "number"
) -> str:
    if lo is not None and hi is not None:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        return f"{_article(kind)} {kind} in {left}{lo:g}, {hi:g}{right}"
    if lo is not None:
        return f"{_article(kind)} {kind} {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{_article(kind)} {kind} {'<' if hi_open else '<='} {hi:g}"
    return f"{_article(kind)} {kind}"


def number(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """``value`` as a float, checked to be finite (or infinite if allowed) and in range.

    Parameters
    ----------
    name : str
        The field's name, as the user wrote it (``"spec.duration"``).
    value
        The value to check: a real number (a bool or a string is refused).
    lo, hi : float, optional
        Bounds, inclusive unless ``lo_open`` / ``hi_open``.
    allow_inf : bool
        Whether an infinity is allowed (NaN never is).

    Raises
    ------
    WrongType
        For a value that is not a real number.
    ValueError
        For NaN, an infinity (unless allowed) or a value out of range.
    """
    if not is_number(value):
        raise WrongType(
            f"{name}: must be {_range_text(lo, hi, lo_open, hi_open)}, got {show(value)}"
        )
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range
        v = math.inf if value > 0 else -math.inf
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(
            f"{name}: must be finite ({_range_text(lo, hi, lo_open, hi_open)}), got {show(value)}"
        )
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name}: must be {'>' if lo_open else '>='} {lo:g}, got {v}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{name}: must be {'<' if hi_open else '<='} {hi:g}, got {v}")
    return v


def positive(name: str, value: Any, hi: float | None = None) -> float:
    """A finite number > 0 (and < ``hi`` if given), such as a step or a tolerance; the
    message states the whole range (``"rtol: must be a finite number > 0 and < 1, got
    -1"``)."""
    what = "a finite number > 0" + ("" if hi is None else f" and < {hi:g}")
    try:
        return number(name, value, lo=0.0, lo_open=True, hi=hi, hi_open=True)
    except ValueError as exc:
        raise type(exc)(f"{name}: must be {what}, got {show(value)}") from None


def integer(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int (Python or NumPy integer, not a bool or a float), in range."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise WrongType(
            f"{name}: must be {_range_text(lo, hi, False, False, 'integer')}, got {show(value)}"
        )
    v = int(value)
    if lo is not None and v < lo:
        raise ValueError(f"{name}: must be an integer >= {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be an integer <= {hi}, got {v}")
    return v


def boolean(name: str, value: Any) -> bool:
    """``value`` as a bool: only ``True``/``False`` (or NumPy's), never ``"no"`` or ``1``."""
    if not isinstance(value, (bool, np.bool_)):
        raise WrongType(f"{name}: must be true or false (a bool), got {show(value)}")
    return bool(value)


def choice(name: str, value: Any, options: Iterable[str]) -> str:
    """``value``, a string that is one of ``options``."""
    opts = tuple(options)
    if not isinstance(value, str) or value not in opts:
        listed = ", ".join(repr(o) for o in opts)
        raise ValueError(f"{name}: must be one of {listed}, got {show(value)}")
    return value


def sequence(
    name: str, value: Any, *, length: int | None = None, what: str = "a list or tuple"
) -> list:
    """``value``'s items, for a list, a tuple or a 1-D array (never a dict, a set or a
    string, whose keys, order or characters would be used)."""
    ok = isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 1)
    if not ok:
        raise WrongType(f"{name}: must be {what}, got {type(value).__name__} {show(value)}")
    items = list(value)
    if length is not None and len(items) != length:
        raise ValueError(f"{name}: must be {what}: {length} items, got {len(items)}")
    return items


def interval(name: str, value: Any, *, allow_inf: bool = True) -> tuple[float, float]:
    """A pair ``(low, high)`` of numbers with ``low < high`` (a list or tuple)."""
    if not (isinstance(value, (list, tuple)) or isinstance(value, np.ndarray)) or len(value) != 2:
        raise WrongType(f"{name}: must be a pair (low, high) of numbers, got {show(value)}")
    lo = number(f"{name}[0]", value[0], allow_inf=allow_inf)
    hi = number(f"{name}[1]", value[1], allow_inf=allow_inf)
    if not lo < hi:
        raise ValueError(f"{name}: need low < high, got ({lo}, {hi})")
    return (lo, hi)


def mapping_keys(name: str, value: Mapping[Any, Any], allowed: Iterable[str]) -> None:
    """Raise unless every key of ``value`` is a string among ``allowed``."""
    known = sorted(allowed)
    bad = [k for k in value if not isinstance(k, str)]
    if bad:
        raise ValueError(f"{name}: keys must be strings among {known}, got {show(bad[0])}")
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(f"{name}: unknown keys {unknown}; allowed: {known}")


def check_depth(name: str, value: Any, limit: int) -> None:
    """Raise unless ``value`` (plain data: dicts and lists) nests at most ``limit`` deep.

    Iterative, so that it cannot overflow the stack on data nested too deeply.
    """
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, Mapping):
            children: Iterable[Any] = v.values()
        elif isinstance(v, (list, tuple)):
            children = v
        else:
            continue
        if depth >= limit:
            raise ValueError(f"{name}: nested too deeply (more than {limit} levels)")
        stack.extend((c, depth + 1) for c in children)


def positive_array(
    name: str, value: Any, *, allow_zero: bool = False, shape: tuple[int, ...] | None = None
) -> np.ndarray:
    """A scalar or array of finite numbers, all > 0 (or >= 0 with ``allow_zero``).

    Bools and strings are refused, also inside lists and arrays.
    """
    bound = ">= 0" if allow_zero else "> 0"
    if is_number(value):
        arr = np.asarray(number(name, value, allow_inf=True))
    elif isinstance(value, (list, tuple, np.ndarray)):
        numeric = isinstance(value, np.ndarray) and value.dtype.kind in "iuf"
        if not numeric and not all(is_number(v) for v in np.asarray(value, dtype=object).ravel()):
            raise WrongType(f"{name}: must be numbers {bound}, got {show(value)}")
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise WrongType(f"{name}: must be numbers {bound}, got {show(value)}") from None
    else:
        raise WrongType(f"{name}: must be a number {bound} or an array of them, got {show(value)}")
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite numbers {bound}, got {show(value)}")
    if allow_zero and np.any(arr < 0):
        raise ValueError(f"{name}: must be >= 0, got {show(value)}")
    if not allow_zero and np.any(arr <= 0):
        raise ValueError(f"{name}: must be > 0, got {show(value)}")
    if shape is not None and arr.shape not in ((), shape):
        raise ValueError(f"{name}: must be a scalar or have shape {shape}, got {arr.shape}")
    return arr
