"""The mechanics of a config tree: frozen dataclass sections nested in one another, read from and written to plain
nested mappings (YAML), addressed by dotted paths (``loss.radar.weight``).

A section is a frozen dataclass whose fields are values or further sections (a field whose annotation is a
dataclass). Each section checks its own values in ``__post_init__`` (start with :func:`check_section`, which turns
YAML 1.1's number strings such as ``5e-05`` into numbers and checks every field against its annotation); a
message names the field, and :func:`build` prefixes the section's path. Field metadata carries the rules a field
obeys beyond its value: ``FORK`` (a fork may change it, see :func:`r4dyn.train.loop.check_fork`), ``RESUME`` (a
resumed run may change it; implies ``FORK``) and ``DERIVED`` (set by the enclosing config, not a key of its own).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping
from typing import Any

from simradar.typed import checked_value

__all__ = ["DERIVED", "FORK", "RESUME", "build", "changeable", "check_section", "flatten", "merged",
           "section_fields", "to_plain", "updated"]

FORK = {"fork": True}
RESUME = {"fork": True, "resume": True}
DERIVED = {"derived": True}


@functools.cache
def _hints(cls) -> dict[str, Any]:
    """The resolved annotations of a section class, once per class (resolving them is most of a section's
    construction time: 0.4 ms a DataSpec before)."""
    return typing.get_type_hints(cls)


def _is_section(hint) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def section_fields(cls) -> dict[str, Any]:
    """``{name: annotation}`` of a section's keys (derived fields left out)."""
    hints = _hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if not f.metadata.get("derived")}


def _coerced(v, hint):
    """A number given as a string (YAML 1.1 reads ``5e-05`` as one; ``--set x=5e-05`` too) as the field's number
    type, a whole float as an int for int fields; anything else unchanged (the type check reports it)."""
    base = hint
    if isinstance(hint, type(int | None)) and type(None) in typing.get_args(hint):
        base = next(a for a in typing.get_args(hint) if a is not type(None))
    if base not in (int, float) or isinstance(v, bool):
        return v
    if isinstance(v, str):
        try:
            return base(float(v)) if base is float else int(v)
        except ValueError:
            return v
    if base is float and isinstance(v, int):
        return float(v)
    if base is int and isinstance(v, float) and v.is_integer():
        return int(v)
    return v


def check_section(obj, skip: tuple[str, ...] = ()) -> None:
    """Coerce and type-check every value field of the frozen section ``obj`` in place (``skip``: fields checked
    by the section itself, with their own words). ValueError ``name must be <what>, got <value>``."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        hint = hints[f.name]
        if f.name in skip or _is_section(hint):
            continue
        v = _coerced(getattr(obj, f.name), hint)
        try:
            v = checked_value(v, hint)
        except ValueError as e:
            raise ValueError(f"{f.name} must be {e}, got {getattr(obj, f.name)!r}") from None
        object.__setattr__(obj, f.name, v)


def build(cls, data: Mapping[str, Any], prefix: str = ""):
    """The section ``cls`` from a nested mapping (missing keys keep their defaults). ValueError (one line, the key's
    dotted path) for a key the section lacks, a non-mapping where a section belongs, or a value its checks refuse."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix.rstrip('.') or 'the config'} must be a mapping of {cls.__name__} keys, "
                         f"got {data!r}")
    keys = section_fields(cls)
    unknown = sorted(set(data) - set(keys))
    if unknown:
        raise ValueError(f"unknown config keys: {', '.join(prefix + str(k) for k in unknown)}")
    defaults = {f.name: f.default_factory() for f in dataclasses.fields(cls)
                if f.default_factory is not dataclasses.MISSING}
    kw = {}
    for name, value in data.items():
        if _is_section(keys[name]) and isinstance(value, Mapping):
            # a section's missing keys keep the defaults of the enclosing field (e.g. a training config's data
            # section augments, a bare DataSpec does not)
            base = to_plain(defaults[name]) if name in defaults else {}
            kw[name] = build(keys[name], merged(base, value), f"{prefix}{name}.")
        elif _is_section(keys[name]):
            kw[name] = build(keys[name], value, f"{prefix}{name}.")
        else:
            kw[name] = value
    try:
        return cls(**kw)
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(("unknown config keys", prefix)) or not prefix else prefix + msg
                         ) from None


def merged(base: Mapping[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """``child`` over ``base``, section by section (``notes`` replaced whole)."""
    out = dict(base)
    for k, v in child.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) and k != "notes":
            out[k] = merged(out[k], v)
        else:
            out[k] = v
    return out


def to_plain(obj) -> dict[str, Any]:
    """The nested mapping of a section (tuples as lists, derived fields left out): what YAML stores."""
    out = {}
    for name, hint in section_fields(type(obj)).items():
        v = getattr(obj, name)
        if _is_section(hint):
            out[name] = to_plain(v)
        elif isinstance(v, tuple):
            out[name] = list(v)
        elif isinstance(v, dict):
            out[name] = dict(v)
        else:
            out[name] = v
    return out


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{dotted path: value}`` of a nested mapping (a section's :func:`to_plain`); every mapping is a section
    except ``notes``, a value of free text entries."""
    out = {}
    for k, v in tree.items():
        if isinstance(v, Mapping) and k != "notes":
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _set(tree: dict[str, Any], path: str, value: Any) -> None:
    *heads, leaf = path.split(".")
    node = tree
    for h in heads:
        if not isinstance(node.get(h), dict):
            raise ValueError(f"unknown config keys: {path}")
        node = node[h]
    if leaf not in node:
        raise ValueError(f"unknown config keys: {path}")
    node[leaf] = value


def updated(obj, changes: Mapping[str, Any]):
    """``obj`` (a section tree) with the dotted paths of ``changes`` set (``{"loss.radar.weight": 0.002}``), every
    section rebuilt and checked. ValueError for an unknown path."""
    tree = to_plain(obj)
    for path, value in changes.items():
        _set(tree, path, value)
    return build(type(obj), tree)


def changeable(cls, rule: str, prefix: str = "") -> frozenset[str]:
    """The dotted paths of the fields of ``cls`` (sections descended) whose metadata carries ``rule``
    (``"fork"`` or ``"resume"``)."""
    out: set[str] = set()
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("derived"):
            continue
        if _is_section(hints[f.name]):
            out |= changeable(hints[f.name], rule, f"{prefix}{f.name}.")
        elif f.metadata.get(rule):
            out.add(prefix + f.name)
    return frozenset(out)
