"""Figures a reader understands without the code: the synth preview carries its legend and depth colour bar."""

from __future__ import annotations

import numpy as np


def test_synth_preview_has_a_legend_band():
    from simradar.synth.camera import depth_colormap
    from simradar.synth.preview import legend_band, render_preview

    img = render_preview(seed=0, preset="tiny", condition="clear", t_s=2.0)
    band = legend_band(img.shape[1], 60.0)
    assert img.shape[0] > band.shape[0] and np.array_equal(img[-band.shape[0]:], band)
    # the colour bar runs from the near colour to the far colour of the LiDAR dots
    row = band[int(0.25 * band.shape[0])]
    x0 = int(np.argmax(np.any(row != 255, axis=1)))
    np.testing.assert_array_equal(row[x0], depth_colormap(np.array([1.0]))[0])
    assert np.any(band == 0)  # the text is drawn
