"""One check of a config value against its field's type annotation and range, shared by simradar's SimConfig
and r4dyn's TrainConfig, so both refuse the same bad YAML with the same words."""

from __future__ import annotations

import math
import types
import typing


def checked_value(v, hint, limit: str | None = None):
    """``v`` if it is of type ``hint`` (bool strictly bool, int not bool, float any finite number, str, ``X | None``,
    ``tuple[...]``, ``dict[str, X]``) and inside ``limit`` ("> 0", ">= 0", ">= -1", "[0, 1)"; None or "any": the
    type only); a list becomes a tuple for tuple fields. Raises ValueError with what was expected ("a finite number
    >= 0"), for the caller to name the field."""
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType):  # X | None
        if v is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(v, bool):
            raise ValueError("true or false")
        return v
    if hint is str:
        if not isinstance(v, str):
            raise ValueError("a string")
        return v
    if origin is tuple:
        if not (isinstance(v, list | tuple) and len(v) == len(args)):
            raise ValueError(f"a list of {len(args)} numbers")
        return tuple(checked_value(x, a) for x, a in zip(v, args, strict=True))
    if origin is dict:
        if not (isinstance(v, dict) and all(isinstance(k, str) for k in v)):
            raise ValueError("a mapping of names to values")
        return {k: checked_value(x, args[1]) for k, x in v.items()}
    if hint is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
        what = "an integer"
    else:  # float
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        what = "a finite number"
    if not ok:
        raise ValueError(what + ("" if limit in (None, "any") else f" {limit}"))
    inside = {None: True, "any": True, "> 0": v > 0, ">= 0": v >= 0, ">= -1": v >= -1,
              "[0, 1)": 0 <= v < 1}[limit]
    if not inside:
        raise ValueError(f"{what} {limit}" if limit != "[0, 1)" else f"{what} in [0, 1)")
    return v
