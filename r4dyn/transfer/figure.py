"""The paper's KITTI qualitative figure: rows = frames, columns = image | each checkpoint's depth.

Depth is shown as inverse depth (Monodepth2 style, magma colour map, near = bright), each panel on its own
colour scale (the 1st and 99th percentile of its inverse depths), as Monodepth2 figures normalise each
disparity map: models whose scales differ (median-scaled monodepth2 against metric radar models, or a model
that has not learned the scale) still show their structure. Each title gives the panel's median depth in metres, and
each panel's colour bar its depths in metres (so a map spanning 0.200-0.201 m does not pass for structure).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np

__all__ = ["figure_tokens", "qualitative_png"]


def figure_tokens(tokens: Sequence[str], n: int) -> list[str]:
    """At most ``n`` tokens evenly spaced over ``tokens`` (first and last included)."""
    if n <= 0 or not tokens:
        return []
    idx = np.unique(np.round(np.linspace(0, len(tokens) - 1, min(n, len(tokens)))).astype(int))
    return [tokens[i] for i in idx]


def qualitative_png(tokens: Sequence[str], images: dict[str, np.ndarray], depths: dict[str, dict[str, np.ndarray]]
                    ) -> bytes:
    """PNG bytes of the figure.

    ``images``: token -> (H, W, 3) RGB in [0, 1]; ``depths``: checkpoint name -> token -> (H, W) depth metres
    (columns in dict order). Tokens missing from ``images`` are skipped.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [t for t in tokens if t in images]
    names = list(depths)
    cols = 1 + len(names)
    h, w = next(iter(images.values())).shape[:2] if images else (1, 2)
    panel_w = 3.2
    fig = Figure(figsize=(panel_w * cols, panel_w * h / w * max(1, len(rows)) + 0.4 * max(1, len(rows))), dpi=100)
    FigureCanvasAgg(fig)
    for r, token in enumerate(rows):
        ax = fig.add_subplot(max(1, len(rows)), cols, r * cols + 1)
        ax.imshow(np.clip(images[token], 0.0, 1.0))
        ax.set_title(token if r else f"image\n{token}", fontsize="x-small")
        ax.axis("off")
        for c, n in enumerate(names):
            ax = fig.add_subplot(max(1, len(rows)), cols, r * cols + 2 + c)
            title = n
            if token in depths[n]:
                depth = np.asarray(depths[n][token], dtype=np.float64)
                inv = 1.0 / np.maximum(depth, 1e-6)
                lo, hi = float(np.percentile(inv, 1)), float(np.percentile(inv, 99))
                im = ax.imshow(inv, cmap="magma", vmin=lo, vmax=max(hi, lo + 1e-9))
                ticks = np.linspace(lo, max(hi, lo + 1e-9), 3)  # the scale is inverse depth: label it in metres
                bar = fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02)
                bar.set_ticks(ticks)
                bar.set_ticklabels([f"{1.0 / t:.3g} m" for t in ticks])
                bar.ax.tick_params(labelsize="xx-small")
                title = f"{n} (median {float(np.median(depth)):.1f} m)"
            ax.set_title(title, fontsize="small")
            ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
