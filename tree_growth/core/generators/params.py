"""Parameter declarations shared by every generator.

Each generator's parameters are one frozen dataclass whose fields carry their range,
tooltip and unit in ``metadata``; the sidebar, the CLI flags and validation are all
derived from it, so they cannot drift apart.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any


def param(default, lo=None, hi=None, doc="", unit="NONE", soft=None, choices=None, label=None):
    """A dataclass field with the metadata the UI and the CLI read.

    ``unit`` is a Blender property unit ('LENGTH', 'NONE', ...); ``soft`` an optional
    (soft_min, soft_max) for slider ranges; ``choices`` a tuple of allowed strings.
    """
    meta = {"min": lo, "max": hi, "doc": doc, "unit": unit, "soft": soft, "choices": choices, "label": label}
    if isinstance(default, tuple):
        return dataclasses.field(default=default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def describe(params_cls) -> list[tuple[str, Any, dict]]:
    """(name, default, metadata) for each field, in declaration order."""
    return [(f.name, f.default, dict(f.metadata)) for f in dataclasses.fields(params_cls)]


def validate(params) -> None:
    """Raise ValueError naming the first parameter that is not finite or out of range."""
    for f in dataclasses.fields(params):
        value, meta = getattr(params, f.name), f.metadata
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or meta.get("choices"):
                if meta.get("choices") and v not in meta["choices"]:
                    raise ValueError(f"{f.name} must be one of {', '.join(meta['choices'])}, not {v!r}")
                continue
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{f.name} must be a finite number, not {v!r}")
            if meta.get("min") is not None and v < meta["min"]:
                raise ValueError(f"{f.name} = {v} is below its minimum {meta['min']}")
            if meta.get("max") is not None and v > meta["max"]:
                raise ValueError(f"{f.name} = {v} is above its maximum {meta['max']}")


def make(params_cls, **values):
    """Build and validate a parameter set, rejecting unknown names with a clear message."""
    known = {f.name: f for f in dataclasses.fields(params_cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown parameter(s) for {params_cls.__name__}: {', '.join(unknown)}; "
                         f"known: {', '.join(known)}")
    coerced = {}
    for name, v in values.items():
        default = known[name].default
        if isinstance(default, bool):
            coerced[name] = bool(v)
        elif isinstance(default, int):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            if not isinstance(v, int):
                raise ValueError(f"{name} must be a whole number, not {v!r}")
            coerced[name] = v
        elif isinstance(default, float):
            coerced[name] = float(v)
        elif isinstance(default, tuple):
            coerced[name] = tuple(float(x) for x in v)
        else:
            coerced[name] = v
    params = params_cls(**coerced)
    validate(params)
    return params


def as_dict(params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()}
