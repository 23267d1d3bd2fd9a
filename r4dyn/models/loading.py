"""Loading a state dict into a network with a one-line answer when it does not fit (torch's message is many lines
and starts with "Error(s) in loading state_dict for DepthNet:", which is all a one-line error would show)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import nn

__all__ = ["load_state", "state_mismatch"]


def state_mismatch(module: nn.Module, state: Mapping[str, Any]) -> str | None:
    """What keeps ``state`` from loading into ``module`` strictly, in one line (None when it fits): the counts of
    missing, unexpected and differently shaped tensors, with the first of each."""
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shaped = [f"{k} {list(getattr(state[k], 'shape', []))} vs {list(own[k].shape)}" for k in own
              if k in state and hasattr(state[k], "shape") and tuple(state[k].shape) != tuple(own[k].shape)]
    parts = [f"{len(v)} {what} (e.g. {', '.join(v[:2])})" for what, v in
             (("missing", missing), ("unexpected", unexpected), ("of another shape", shaped)) if v]
    return "; ".join(parts) or None


def load_state(module: nn.Module, state: Mapping[str, Any], what: str) -> None:
    """``module.load_state_dict(state)`` (strict); ValueError ``what: the weights do not fit <Module>: ...`` (one
    line, :func:`state_mismatch`) when they do not."""
    problem = state_mismatch(module, state)
    if problem is not None:
        raise ValueError(f"{what}: the weights do not fit {type(module).__name__}: {problem}")
    module.load_state_dict(state)
