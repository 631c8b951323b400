"""Parameter declarations shared by every generator and by the settings schema.

Each group of settings is one frozen dataclass whose fields carry their range, tooltip and
unit in ``metadata``; the sidebar, the redo panel, the CLI flags, presets and validation are
all derived from it (see ``core.settings``), so they cannot drift apart.

Values are checked strictly: a yes/no setting takes only True or False (``"no"`` is an
error, not True), a whole number no fractions, and every number is finite and in range.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any

from ..errors import TreeGrowthError


def param(default, lo=None, hi=None, doc="", unit="NONE", soft=None, choices=None, label=None):
    """A dataclass field with the metadata the UI and the CLI read.

    ``unit`` is a Blender property unit ('LENGTH', 'NONE', ...); ``soft`` an optional
    (soft_min, soft_max) for slider ranges; ``choices`` a tuple of allowed strings.
    """
    meta = {"min": lo, "max": hi, "doc": doc, "unit": unit, "soft": soft, "choices": choices, "label": label}
    return dataclasses.field(default=default, metadata=meta)


def describe(params_cls) -> list[tuple[str, Any, dict]]:
    """(name, default, metadata) for each field, in declaration order."""
    return [(f.name, f.default, dict(f.metadata)) for f in dataclasses.fields(params_cls)]


def shown(value, limit=60) -> str:
    """``repr(value)`` cut to ``limit`` characters for a message: a hostile value (a megabyte
    string from a preset, a 5000-digit integer whose repr Python itself refuses) must not become
    a megabyte status-bar line or a second error."""
    try:
        text = repr(value)
    except ValueError:  # an int past sys.get_int_max_str_digits()
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def names_shown(names, most=5) -> str:
    """Setting names for a message: at most ``most``, each cut to 40 characters (a script's or a
    file's junk keys must not make the message longer than the screen)."""
    names = [n if len(n) <= 40 else n[:37] + "..." for n in names]
    extra = f" and {len(names) - most} more" if len(names) > most else ""
    return ", ".join(names[:most]) + extra


def _check_range(name, v, meta):
    if meta.get("min") is not None and v < meta["min"]:
        raise TreeGrowthError(f"{name} = {shown(v)} is below its minimum {meta['min']}")
    if meta.get("max") is not None and v > meta["max"]:
        raise TreeGrowthError(f"{name} = {shown(v)} is above its maximum {meta['max']}")


def _number(name, v, whole):
    """``v`` as an int (``whole``) or float, refusing bools, strings, fractions and non-finite values."""
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        kind = "a whole number" if whole else "a number"
        raise TreeGrowthError(f"{name} must be {kind}, not {shown(v)}")
    if isinstance(v, numbers.Integral):  # finite by nature; float() of 10**400 would overflow
        return int(v) if whole else _float_of(name, v)
    if not math.isfinite(float(v)):
        raise TreeGrowthError(f"{name} must be a finite number, not {shown(v)}")
    if whole:
        if float(v).is_integer():
            return int(v)
        raise TreeGrowthError(f"{name} must be a whole number, not {shown(v)}")
    return float(v)


def _float_of(name, v):
    try:
        return float(v)
    except OverflowError:
        raise TreeGrowthError(f"{name} = {shown(v)} is too large for a number") from None


def coerce(name, default, meta, value):
    """One setting's value, checked against its declaration (type, choices, range)."""
    if meta.get("choices"):
        if not isinstance(value, str) or value not in meta["choices"]:
            raise TreeGrowthError(f"{name} must be one of {', '.join(meta['choices'])}, not {shown(value)}")
        return value
    if isinstance(default, bool):
        if isinstance(value, bool) or type(value).__name__ == "bool_":  # numpy's bool too, nothing else
            return bool(value)
        raise TreeGrowthError(f"{name} is a yes/no setting: give True or False, not {shown(value)}")
    if isinstance(default, tuple):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != len(default):
            raise TreeGrowthError(f"{name} must be {len(default)} numbers, not {shown(value)}")
        out = tuple(_number(name, v, False) for v in value)
        for v in out:
            _check_range(name, v, meta)
        return out
    if isinstance(default, str):
        if not isinstance(value, str):
            raise TreeGrowthError(f"{name} must be text, not {shown(value)}")
        return value
    out = _number(name, value, isinstance(default, int))
    _check_range(name, out, meta)
    return out


def validate(params) -> None:
    """Raise TreeGrowthError naming the first parameter that is of the wrong kind or out of range."""
    for f in dataclasses.fields(params):
        coerce(f.name, f.default, f.metadata, getattr(params, f.name))


def make(params_cls, **values):
    """Build and validate a parameter set, rejecting unknown names with a clear message."""
    known = {f.name: f for f in dataclasses.fields(params_cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise TreeGrowthError(f"unknown parameter(s) for {params_cls.__module__.rsplit('.', 1)[-1]}: "
                              f"{names_shown(unknown)}; known: {', '.join(known)}")
    coerced = {name: coerce(name, known[name].default, known[name].metadata, v) for name, v in values.items()}
    try:
        return params_cls(**coerced)  # a __post_init__ may check settings against each other
    except TreeGrowthError:
        raise
    except ValueError as exc:
        raise TreeGrowthError(str(exc)) from None


def as_dict(params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()}
