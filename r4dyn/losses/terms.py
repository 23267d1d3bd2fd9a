"""The terms of the training objective and the sample keys each reads (PackNet-SfM's train requirements): the
trainer asks :func:`required_keys` before a step instead of each code path checking its own keys.

``L = L_p + lambda_1 L_s + lambda_2 L_v + lambda_3 L_r`` (paper Eq. final_loss), or the L1 to the projected LiDAR
alone (``data.lidar_supervision``, the Lin et al. row). The depth network's inputs are listed as the term ``input``.
"""

from __future__ import annotations

from dataclasses import dataclass

from r4dyn.data import sample as S
from r4dyn.radar.modes import supervision_mode

__all__ = ["Term", "active_terms", "required_keys"]


@dataclass(frozen=True)
class Term:
    """One term: its log name, the paper's symbol and the sample keys it reads."""

    name: str
    symbol: str
    keys: tuple[str, ...]


def active_terms(cfg, use_radar: bool) -> tuple[Term, ...]:
    """The terms a training config (:class:`r4dyn.train.TrainConfig`) computes in a step; ``use_radar``: the weak
    radar supervision is on in this epoch."""
    data = cfg.data
    inputs = (S.IMAGE_AUG,) + ((S.RADAR_IMAGE,) if data.radar_input else ())
    terms = [Term("input", "-", inputs)]
    if data.lidar_supervision:
        return (*terms, Term("lidar", "L1", (S.IMAGE, S.LIDAR_DEPTH)))
    terms += [Term("photometric", "L_p", (S.IMAGE, S.IMAGE_PREV, S.IMAGE_NEXT, S.K)),
              Term("smoothness", "L_s", (S.IMAGE,))]
    if cfg.loss.velocity:
        terms.append(Term("velocity", "L_v", (S.TRANSLATION_PREV, S.TRANSLATION_NEXT)))
    if use_radar:
        weighted = supervision_mode(data.supervision_mode).weighted
        terms.append(Term("radar", "L_r", (S.RADAR_SOURCE_PIXEL, S.RADAR_DEPTH, S.RADAR_MASK)
                          + ((S.RADAR_WEIGHT,) if weighted else ())))
    return tuple(terms)


def required_keys(cfg, use_radar: bool) -> tuple[str, ...]:
    """Every sample key a step of ``cfg`` reads, each once, in the order of the terms."""
    return tuple(dict.fromkeys(k for t in active_terms(cfg, use_radar) for k in t.keys))
