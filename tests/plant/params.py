"""Scenario tables -> parameter dataclasses: unknown keys are errors, `preset` names a base.

Why one helper: [vehicle] and [brakes] both accept `preset = "<name>"` (a data sheet, a
hydraulics preset) with further keys overriding it, and both must reject a typo by name.
"""

from __future__ import annotations

from dataclasses import fields


def kwargs_from_table(cls, d: dict, where: str, presets: dict | None = None, what: str = "preset") -> dict:
    """Constructor keywords for cls from the table d: the preset's fields (if any), then d's keys."""
    names = {f.name for f in fields(cls)} | ({"preset"} if presets is not None else set())
    for k in d:
        if k not in names:
            raise ValueError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(names))})")
    d = dict(d)
    base = {}
    if presets is not None and "preset" in d:
        name = d.pop("preset")
        if name not in presets:
            raise ValueError(f"{where}.preset: unknown {what} {name!r} (known: {', '.join(presets)})")
        base = {f.name: getattr(presets[name], f.name) for f in fields(cls)}
    return {**base, **d}
