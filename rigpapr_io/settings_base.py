"""One mechanism for option dataclasses: checks declared on the field, presets by name, one resolution rule.

A settings class is a frozen dataclass whose fields say what they accept with ``option(...)``::

    @dataclass(frozen=True)
    class MySettings:
        scale: float = option(1.0, gt=0, unit="x point radius")
        mode: str = option("a", choices=("a", "b"))

        def __post_init__(self):
            check_options(self)

``check_options`` raises InputError naming ``Class.field``, what was expected and what was given.
``resolve(cls, presets, settings, options, kind)`` turns a preset name, an instance or None (the
"default" preset) plus keyword overrides into an instance, with the same errors for every writer.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .errors import InputError

__all__ = ["option", "check_options", "resolve", "pick_settings"]


def option(
    default: Any,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    choices: tuple | None = None,
    none_ok: bool = False,
    integer: bool = False,
    unit: str = "",
):
    """A dataclass field with its checks: bounds (``ge``/``gt``/``le``; finite numbers), ``choices`` (one
    of), ``none_ok`` (None allowed), ``integer`` (a whole number); ``unit`` is documentation."""
    meta = {
        "ge": ge,
        "gt": gt,
        "le": le,
        "choices": choices,
        "none_ok": none_ok,
        "integer": integer,
        "unit": unit,
    }
    return dataclasses.field(default=default, metadata={"rigpapr": meta})


def _problem(value, m: dict) -> str | None:
    if value is None:
        return None if m["none_ok"] else "must not be None"
    if m["choices"] is not None:
        return None if value in m["choices"] else f"expected one of {list(m['choices'])}"
    bounded = any(m[k] is not None for k in ("ge", "gt", "le")) or m["integer"]
    if not bounded:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "must be a finite number"
    if m["integer"] and int(value) != value:
        return "must be a whole number"
    if m["ge"] is not None and not value >= m["ge"]:
        return f"must be >= {m['ge']}"
    if m["gt"] is not None and not value > m["gt"]:
        return f"must be > {m['gt']}"
    if m["le"] is not None and not value <= m["le"]:
        return f"must be <= {m['le']}"
    return None


def check_options(obj) -> None:
    """Check every ``option`` field of dataclass instance ``obj``; InputError on the first that fails."""
    for f in dataclasses.fields(obj):
        m = f.metadata.get("rigpapr")
        if m is None:
            continue
        value = getattr(obj, f.name)
        why = _problem(value, m)
        if why:
            none = " or None" if m["none_ok"] and value is not None else ""
            raise InputError(f"{type(obj).__name__}.{f.name}: {why}{none}, got {value!r}")


def resolve(cls, presets: dict, settings=None, options: dict | None = None, kind: str = "settings"):
    """An instance of ``cls`` from ``settings`` (an instance, a preset name of ``presets`` or None for
    "default") with ``options`` (field name -> value) overriding its fields. InputError names ``kind``
    on an unknown preset, an unknown option or a value of the wrong type."""
    options = options or {}
    if settings is None:
        settings = presets["default"]
    elif isinstance(settings, str):
        if settings not in presets:
            raise InputError(f"unknown {kind} preset {settings!r}; presets: {sorted(presets)}")
        settings = presets[settings]
    elif not isinstance(settings, cls):
        raise InputError(
            f"{kind}: expected {cls.__name__} or a preset name, got {type(settings).__name__}"
        )
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InputError(f"unknown {kind} option(s) {unknown}; options: {sorted(names)}")
    return dataclasses.replace(settings, **options) if options else settings


def pick_settings(settings, preset):
    """A writer's ``settings`` or its ``preset=`` keyword (the same thing by another name); both: InputError."""
    if settings is not None and preset is not None:
        raise InputError("give the writer settings or preset=, not both")
    return preset if preset is not None else settings
