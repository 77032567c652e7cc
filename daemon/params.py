"""Declaring a parameter once: type, default, unit, bounds and meaning.

Every tunable number of the system is a field of a frozen dataclass declared with
:func:`param`.  The dataclass is the single declaration: the math modules take it (or its
fields as keyword arguments), ``config.toml`` mirrors it section by section, and the loader in
:mod:`daemon.config` validates a file against it.  This module imports only the standard
library so that the pure-math packages can use it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any


class ParamError(ValueError):
    """A parameter value is invalid; ``key`` names it (``section.name`` where known)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key
        self.message = message


def param(
    default: Any,
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    choices: tuple | None = None,
    doc: str = "",
    startup_only: str = "",
) -> Any:
    """A dataclass field carrying its unit, bounds and meaning as metadata.

    ``lo``/``hi`` are inclusive unless ``lo_open`` (then ``value > lo``).  The field's type
    annotation is the type that is checked (``float`` also accepts ``int``).  ``startup_only``:
    why the value cannot change while a node runs ("" = it can, where its section is a runtime
    section of a node); it is read once at start, or changing it could switch a safety off.
    """
    meta = {
        "unit": unit,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "choices": choices,
        "doc": doc,
        "startup_only": startup_only,
    }
    if isinstance(default, (list, dict, set)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_TYPES = {"float": float, "int": int, "str": str, "bool": bool, "tuple": tuple, "list": list}


def _annotation_type(f: dataclasses.Field) -> type:
    ann = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    base = ann.split("[")[0].strip()
    return _TYPES.get(base, object)


def coerce_value(f: dataclasses.Field, value: Any, key: str) -> Any:
    """Check ``value`` against field ``f``'s type, bounds and choices; return it typed."""
    want = _annotation_type(f)
    meta = f.metadata
    if want is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(key, f"must be finite, got {value!r}")
    elif want is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(key, f"expected an integer, got {type(value).__name__} {value!r}")
    elif want is bool:
        if not isinstance(value, bool):
            raise ParamError(key, f"expected true or false, got {type(value).__name__} {value!r}")
    elif want is str:
        if not isinstance(value, str):
            raise ParamError(key, f"expected a string, got {type(value).__name__} {value!r}")
    elif want in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ParamError(key, f"expected a list, got {type(value).__name__} {value!r}")
        value = want(value)
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ParamError(key, f"must be one of {', '.join(map(str, meta['choices']))}; got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None:
        if meta.get("lo_open") and not value > lo:
            raise ParamError(key, f"must be > {lo} {meta.get('unit', '')}".rstrip() + f"; got {value!r}")
        if not meta.get("lo_open") and value < lo:
            raise ParamError(key, f"must be >= {lo} {meta.get('unit', '')}".rstrip() + f"; got {value!r}")
    if hi is not None and value > hi:
        raise ParamError(key, f"must be <= {hi} {meta.get('unit', '')}".rstrip() + f"; got {value!r}")
    return value


def runtime_settable(f: dataclasses.Field) -> str | None:
    """None if field ``f`` may change at run time, else the reason it may not."""
    return f.metadata.get("startup_only") or None


def build(cls: type, values: dict[str, Any], section: str = "") -> Any:
    """Construct dataclass ``cls`` from ``values``, rejecting unknown keys and bad values."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{section}." if section else ""
    for name in values:
        if name not in fields:
            raise ParamError(prefix + name, f"unknown key (known: {', '.join(sorted(fields))})")
    typed = {name: coerce_value(fields[name], v, prefix + name) for name, v in values.items()}
    obj = cls(**typed)
    check(obj, section)
    return obj


def check(obj: Any, section: str = "") -> None:
    """Validate every field of a params dataclass instance (used by math classes too)."""
    prefix = f"{section}." if section else ""
    for f in dataclasses.fields(obj):
        coerce_value(f, getattr(obj, f.name), prefix + f.name)
    post = getattr(obj, "validate", None)
    if callable(post):
        try:
            post()
        except ParamError as err:
            if prefix and not err.key.startswith(prefix):
                raise ParamError(prefix + err.key, err.message) from None
            raise


def describe(cls: type) -> list[dict[str, Any]]:
    """One row per field: name, type, default, unit, bounds, doc (for docs and ``config``)."""
    rows = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        rows.append({"name": f.name, "type": _annotation_type(f).__name__, "default": default, **f.metadata})
    return rows
