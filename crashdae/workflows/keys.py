"""``crashdae keys``: every key a case's ``--set`` accepts, with its value, unit, range
and meaning, read from the case's schema (the same Fields the loaders check)."""
from __future__ import annotations

import math

from crashdae.core.schema import REQUIRED, Field, OneOf, bounds_of, toml_value

#: a key's unit by the end of its name (docs/models: every key's unit is in its name)
UNIT_SUFFIXES = (
    ("_m3_per_s_Pa", "m^3/(s Pa)"), ("_J_per_kgK", "J/(kg K)"), ("_kg_per_mol", "kg/mol"),
    ("_kg_per_m3", "kg/m^3"), ("_kg_per_s", "kg/s"), ("_m2_per_N", "m^2/N"),
    ("_N_per_m", "N/m"), ("_Pa_per_s", "Pa/s"), ("_Nm2", "N m^2"), ("_mps2", "m/s^2"),
    ("_mps", "m/s"), ("_m2", "m^2"), ("_m3", "m^3"), ("_kg", "kg"), ("_Pa", "Pa"),
    ("_N", "N"), ("_K", "K"), ("_s", "s"), ("_m", "m"))


def unit_of(key: str) -> str:
    """The unit a key's name ends with ("" for a ratio, a count or text)."""
    leaf = key.rsplit(".", 1)[-1]
    return next((unit for suffix, unit in UNIT_SUFFIXES if leaf.endswith(suffix)), "")


def range_text(field: Field) -> str:
    """The values a key accepts, as an interval (refused outside) and the range it was
    checked on (a warning outside), or its choices."""
    if isinstance(field.check, OneOf):
        return "one of " + ", ".join(map(str, field.check.choices))
    if field.kind not in ("number", "list"):
        return ""
    try:
        refusing, warning = bounds_of(field)
    except TypeError:                       # a check written as code: its reason says
        return "see its check"
    text = _interval(refusing)
    return text + (f"; checked on {_interval(warning)}" if warning else "")


def _interval(parts) -> str:
    lo, lo_open, hi, hi_open = -math.inf, True, math.inf, True
    for b in parts:
        if b.lo > lo or (b.lo == lo and b.lo_open):
            lo, lo_open = b.lo, b.lo_open
        if b.hi < hi or (b.hi == hi and b.hi_open):
            hi, hi_open = b.hi, b.hi_open
    if lo == -math.inf and hi == math.inf:
        return "any"
    return (f"{'(' if lo_open or lo == -math.inf else '['}{lo:g}, "
            f"{hi:g}{')' if hi_open or hi == math.inf else ']'}")


def key_rows(case) -> list[dict]:
    """One row per key of ``case.schema()``: key, value (as ``--set`` takes it), unit,
    range, meaning; sorted by key."""
    values = case.settings()
    rows = []
    for key, field in sorted(case.schema().items()):
        value = values.get(key, None if field.default is REQUIRED else field.default)
        rows.append({"key": key, "value": None if value is None else toml_value(value),
                     "unit": unit_of(key), "range": range_text(field), "meaning": field.doc})
    return rows


def format_rows(rows: list[dict], width: int = 24) -> str:
    """The rows as a fixed-width table (a long value is cut with "...")."""
    def cut(text, n):
        text = text or ""
        return text if len(text) <= n else text[:n - 3] + "..."
    key_w = max(len(r["key"]) for r in rows)
    lines = [f"{'key':{key_w}s}  {'value':{width}s}  {'unit':10s}  {'range':34s}  meaning"]
    for r in rows:
        lines.append(f"{r['key']:{key_w}s}  {cut(r['value'], width):{width}s}  {r['unit']:10s}  "
                     f"{cut(r['range'], 34):34s}  {r['meaning']}".rstrip())
    return "\n".join(lines)
