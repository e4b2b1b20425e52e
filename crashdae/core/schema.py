"""Model files (TOML) with a schema: types, defaults, checks, dotted overrides.

Every error names its origin (the file, or ``--set``), the dotted key and the
reason, and is raised as :class:`ConfigError`; the CLI prints it as one line
``error: <origin>: <key>: <reason>`` and exits with code 2.
"""
from __future__ import annotations

import copy
import difflib
import json
import math
import numbers
import tomllib
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable


class RangeWarning(UserWarning):
    """A value the model accepts but was not checked on: the run goes on, and the CLI
    prints one ``warning:`` line naming the key and the range."""


class ConfigError(ValueError):
    def __init__(self, origin: str, key: str, reason: str):
        self.origin, self.key, self.reason = origin, key, reason
        super().__init__(f"{origin}: {key}: {reason}" if key else f"{origin}: {reason}")


@dataclass(frozen=True)
class Field:
    """One key: its type ('number', 'string', 'bool', 'list'), default and check.

    ``check(value)`` returns a reason string when the value is invalid (refused);
    ``warn(value)`` one when it is outside the range checked against evidence (the
    run goes on with a :class:`RangeWarning`).  A default of ``REQUIRED`` makes the
    key mandatory.
    """

    kind: str
    default: Any
    check: Callable[[Any], str | None] | None = None
    doc: str = ""
    warn: Callable[[Any], str | None] | None = None


REQUIRED = object()


@dataclass(frozen=True)
class Bounds:
    """A range check that can be read as data (the exported C program applies the same
    table): ``lo < v`` or ``lo <= v`` and ``v < hi`` or ``v <= hi``; ``text`` is the
    reason given for a value outside, before ``(got v)``."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    text: str = ""
    note: str = ""              # after the value: where the range is documented

    def holds(self, v) -> bool:
        return ((v > self.lo if self.lo_open else v >= self.lo)
                and (v < self.hi if self.hi_open else v <= self.hi))

    def __call__(self, v):
        return None if self.holds(v) else f"{self.text} (got {v:g}{self.note})"

    @property
    def parts(self) -> tuple["Bounds", ...]:
        return (self,)


positive = Bounds(lo=0, lo_open=True, text="must be > 0")
non_negative = Bounds(lo=0, text="must be >= 0")


def greater_than(lo):
    return Bounds(lo=lo, lo_open=True, text=f"must be > {lo:g}")


def in_range(lo, hi):
    return Bounds(lo, hi, lo_open=True, text=f"must be in ({lo:g}, {hi:g}]")


def _unit(unit):
    return f" {unit}" if unit else ""


def within(lo, hi, unit=""):
    """The range the model is meant for: values outside are refused, with the range."""
    return Bounds(lo, hi, text=f"must be within [{lo:g}, {hi:g}]{_unit(unit)}, the range "
                               "the model is meant for",
                  note="; docs/validation.md, input checks")


def checked_on(lo, hi, unit="", evidence=""):
    """The range the model was checked on (``evidence``): outside it a run goes on, with
    one warning line."""
    return Bounds(lo, hi, text=f"outside [{lo:g}, {hi:g}]{_unit(unit)}, the range "
                               f"{evidence}; results there are extrapolation")


@dataclass(frozen=True)
class Each:
    """``check`` on every entry of a list."""

    check: Callable

    def __call__(self, values):
        for i, v in enumerate(values):
            reason = self.check(v)
            if reason:
                return f"entry {i}: {reason}"
        return None

    @property
    def parts(self):
        return self.check.parts


def each(check):
    return Each(check)


@dataclass(frozen=True)
class Both:
    """The first reason any of ``checks`` gives."""

    checks: tuple

    def __call__(self, v):
        for c in self.checks:
            reason = c(v)
            if reason:
                return reason
        return None

    @property
    def parts(self):
        return tuple(b for c in self.checks for b in c.parts)


def both(*checks):
    return Both(checks)


@dataclass(frozen=True)
class Increasing:
    """A list of positive, strictly increasing numbers (a piecewise-linear curve's
    breakpoints)."""

    def __call__(self, v):
        if any(b <= a for a, b in zip([0.0] + v, v)):
            return f"must be positive and increasing (got {v})"
        return None

    @property
    def parts(self):
        return (positive,)


increasing_positive = Increasing()


def numeric_values(items) -> dict[str, float]:
    """The numbers of (key, value) pairs, each list entry as ``key[i]`` (the parameter
    names of list keys); strings and booleans left out."""
    out = {}
    for key, value in items:
        if isinstance(value, (bool, str)):
            continue
        if isinstance(value, list):
            if all(isinstance(v, (int, float)) for v in value):
                out.update({f"{key}[{i}]": float(v) for i, v in enumerate(value)})
            continue
        out[key] = float(value)
    return out


def bounds_of(field: "Field") -> tuple[tuple[Bounds, ...], tuple[Bounds, ...]]:
    """(refusing, warning) bounds of a number or list field, as data; a check that is
    not made of Bounds raises TypeError (the exported program could not apply it)."""
    def parts(check):
        if check is None:
            return ()
        if not hasattr(check, "parts"):
            raise TypeError(f"{check!r} is not made of Bounds")
        return check.parts
    return parts(field.check), parts(field.warn)


@dataclass(frozen=True)
class OneOf:
    """A value among ``choices`` (readable as data: ``crashdae keys`` lists them)."""

    choices: tuple

    def __call__(self, v):
        return None if v in self.choices else (
            f"must be one of {', '.join(map(repr, self.choices))} (got {v!r})")


def one_of(*choices):
    return OneOf(choices)


def _typed(kind: str, value: Any) -> str | None:
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {type(value).__name__} {value!r}"
        if not math.isfinite(value):
            return f"must be a finite number (got {value!r})"
    elif kind == "string" and not isinstance(value, str):
        return f"expected a string, got {value!r}"
    elif kind == "bool" and not isinstance(value, bool):
        return f"expected true or false, got {value!r}"
    elif kind == "list" and not (isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        return f"expected a list of numbers, got {value!r}"
    elif kind == "list" and not all(math.isfinite(v) for v in value):
        return f"every entry must be a finite number (got {value!r})"
    return None


def is_increasing(field: "Field") -> bool:
    c = field.check
    return isinstance(c, Increasing) or (isinstance(c, Both) and any(
        isinstance(x, Increasing) for x in c.checks))


def check_repeated(overrides, origin: str = "--set") -> None:
    """The same key set twice in one request is refused: neither silently wins."""
    seen = set()
    for text in overrides or []:
        key = text.split("=", 1)[0].strip()
        if key in seen:
            raise ConfigError(origin, key, "set twice; give each key once")
        seen.add(key)


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, path + "."))
        else:
            flat[path] = value
    return flat


def read_toml(path: str | Path) -> dict:
    path = Path(path)
    if path.is_dir():
        raise ConfigError(str(path), "", "is a folder, not a model file")
    if path.exists() and not path.is_file():
        raise ConfigError(str(path), "", "is not a regular file")
    if not path.is_file():
        raise ConfigError(str(path), "", "no such file")
    try:
        return copy.deepcopy(_parsed(path.read_text()))
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "", f"TOML syntax: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(str(path), "", "not a UTF-8 text file") from None


@lru_cache(maxsize=64)
def _parsed(text: str) -> dict:
    """A file's TOML, parsed once per text: a sweep loads the same four model files for
    every row (parsing them was 23 ms of a 0.26 s crash row); callers get a copy."""
    return tomllib.loads(text)


def toml_value(v) -> str:
    """``v`` (a number, text, boolean or list of them) as a TOML value: what
    parse_override reads back as ``v``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def parse_override(text: str) -> tuple[str, Any]:
    """'a.b=VALUE' -> ('a.b', value typed as TOML; bare words are strings)."""
    if "=" not in text:
        raise ConfigError("--set", text, "expected KEY=VALUE")
    key, raw = (part.strip() for part in text.split("=", 1))
    if not key:
        raise ConfigError("--set", text, "empty key")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def unknown_key(key: str, known, hints: dict[str, str] | None = None) -> str:
    """The reason for an unknown ``key``: "unknown key", with the closest ``known`` keys
    ("did you mean ..."), or ``hints[key]`` (a key of another namespace, such as a bag
    file's key given to a crash without its ``airbag.`` prefix) first."""
    hint = (hints or {}).get(key)
    if hint:
        return f"unknown key; did you mean {hint}?"
    close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.75)
    close += [k for k in known if k.endswith("." + key) and k not in close][:3 - len(close)]
    if not close:
        return "unknown key (crashdae keys SOURCE lists them)"
    return f"unknown key; did you mean {' or '.join(close)}?"


def validate(schema: dict[str, Field], flat: dict[str, Any], origins: dict[str, str],
             optional_prefixes: tuple[str, ...] = ()) -> dict[str, Any]:
    """Check ``flat`` (dotted keys) against ``schema``; fill defaults.

    Keys under ``optional_prefixes`` (free-form text such as ``description``)
    are kept unchecked.
    """
    out: dict[str, Any] = {}
    for key, value in flat.items():
        if key.startswith(optional_prefixes):
            out[key] = value
            continue
        if key not in schema:
            raise ConfigError(origins.get(key, "?"), key, unknown_key(key, schema))
        fld = schema[key]
        reason = _typed(fld.kind, value) or (fld.check(value) if fld.check else None)
        if reason:
            raise ConfigError(origins.get(key, "?"), key, reason)
        caution = (fld.warn(value) if fld.kind == "number" else None) if fld.warn else None
        if caution:
            warnings.warn(RangeWarning(f"{origins.get(key, '?')}: {key}: {caution}"),
                          stacklevel=2)
        out[key] = (float(value) if fld.kind == "number" else
                    [float(v) for v in value] if fld.kind == "list" else value)
    for key, fld in schema.items():
        if key not in out:
            if fld.default is REQUIRED:
                raise ConfigError(origins.get("", "?"), key, "missing (required)")
            out[key] = fld.default
    return out


def load(path: str | Path, schema: dict[str, Field], overrides: list[str] | None = None,
         optional_prefixes: tuple[str, ...] = ("description",),
         hints: dict[str, str] | None = None) -> dict[str, Any]:
    """Read, override and validate a model file -> flat dict of dotted keys (``hints``:
    unknown_key's)."""
    origin = str(path)
    flat = flatten(read_toml(path))
    origins = {key: origin for key in flat}
    origins[""] = origin
    check_repeated(overrides)
    for text in overrides or []:
        key, value = parse_override(text)
        if key not in schema:
            raise ConfigError("--set", key, unknown_key(key, schema, hints))
        flat[key] = value
        origins[key] = "--set"
    return validate(schema, flat, origins, optional_prefixes)


#: output points a run may ask for (memory: 1e7 points x 150 signals x 8 bytes = 12 GB)
MAX_OUTPUT_POINTS = 1e7


def origin_of(overrides, path) -> Callable[[str], str]:
    """key -> "--set" where an override gave it, else the file ``path``."""
    given = {text.split("=", 1)[0].strip() for text in overrides or []}
    return lambda key: "--set" if key in given else str(path)


def check_output_grid(values, t_end_key, step_key, where: Callable[[str], str]) -> None:
    """t_end / output step output points at most MAX_OUTPUT_POINTS; ``where(key)`` names
    the origin of a key."""
    n = values[t_end_key] / values[step_key]
    if n < 2:
        raise ConfigError(where(t_end_key), t_end_key,
                          f"{values[t_end_key]:g} s is less than two output steps of "
                          f"{values[step_key]:g} s")
    if n > MAX_OUTPUT_POINTS:
        raise ConfigError(where(step_key), step_key,
                          f"{n:.3g} output points up to {t_end_key} = {values[t_end_key]:g} s "
                          f"(at most {MAX_OUTPUT_POINTS:.0e}): a larger step")
