"""Loading a state dict into a network with a one-line answer when it does not fit (torch's message is many lines
and starts with "Error(s) in loading state_dict for DepthNet:", which is all a one-line error would show)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["load_state", "non_finite", "state_mismatch"]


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


def non_finite(state: Mapping[str, Any]) -> list[str]:
    """The names of the floating-point tensors of ``state`` holding NaN or inf."""
    return [k for k, v in state.items() if torch.is_tensor(v) and v.is_floating_point() and
            not bool(torch.isfinite(v).all())]


def load_state(module: nn.Module, state: Mapping[str, Any], what: str) -> None:
    """``module.load_state_dict(state)`` (strict); ValueError (one line) when the weights do not fit
    (:func:`state_mismatch`) or hold NaN or inf (a diverged run: its depth would be all zeros, scored as if real)."""
    problem = state_mismatch(module, state)
    if problem is not None:
        raise ValueError(f"{what}: the weights do not fit {type(module).__name__}: {problem}")
    bad = non_finite(state)
    if bad:
        raise ValueError(f"{what}: {len(bad)} weight tensors hold NaN or inf (e.g. {', '.join(bad[:2])}): the run "
                         f"diverged; use an earlier checkpoint")
    module.load_state_dict(state)
