"""Property tests (hypothesis): codec round trips and the fast FoV test against its definition."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from simradar.io.pcd import FIELD_NAMES, RADAR_DTYPE, decode_radar_pcd, empty_records, encode_radar_pcd
from simradar.spec import ars408
from simradar.stages.fov import OUTSIDE, beam_index, fov_mask

SPEC = ars408()


@st.composite
def radar_records(draw):
    n = draw(st.integers(min_value=1, max_value=40))
    rec = empty_records(n)
    for name in FIELD_NAMES:
        dt = RADAR_DTYPE[name]
        if dt.kind == "f":
            rec[name] = draw(arrays(np.float32, n, elements=st.floats(-1e4, 1e4, width=32)))
        else:
            info = np.iinfo(dt)
            rec[name] = draw(arrays(dt.newbyteorder("="), n, elements=st.integers(info.min, info.max)))
    return rec


@settings(max_examples=60, deadline=None)
@given(radar_records(), st.binary(max_size=64))
def test_pcd_round_trip_is_bit_exact_with_any_padding(rec, padding):
    out = decode_radar_pcd(encode_radar_pcd(rec) + padding)
    assert out.tobytes() == rec.tobytes()


points = arrays(np.float64, st.tuples(st.integers(1, 200), st.just(3)),
                elements=st.floats(-300.0, 300.0, allow_nan=False))


@settings(max_examples=80, deadline=None)
@given(points)
def test_fast_fov_mask_equals_its_definition(xyz):
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    el = np.arctan2(xyz[:, 2], r)
    expected = (r >= SPEC.min_range_m) & (np.abs(el) <= SPEC.elevation_half_fov_rad) & (
        beam_index(SPEC, r, az) != OUTSIDE)
    got = fov_mask(SPEC, xyz)
    # points within 1e-9 of a boundary may fall either way (float rounding of the two formulations)
    margin = np.abs(np.abs(el) - SPEC.elevation_half_fov_rad) < 1e-9
    np.testing.assert_array_equal(got[~margin], expected[~margin])
