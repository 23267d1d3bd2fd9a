"""Weather/light condition of a nuScenes scene from its description (SPEC section 3).

'night' or 'rain' when that substring occurs in the lower-cased ``scene.description`` ('night' wins
when both occur), else 'day-clear'. The function lives in `r4dyn.data.sample`; it is re-exported
here so evaluation code has one import point and there is a single definition.
"""

from __future__ import annotations

from r4dyn.data.sample import condition_of

CONDITIONS: tuple[str, ...] = ("day-clear", "rain", "night")

__all__ = ["CONDITIONS", "condition_of"]
