import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nidtools.preprocess.refine import mask_boundary, refine_mask


def _reference(mask, depth, r):
    """The paper's rule, literally, with Python loops (refines every mask part)."""
    H, W = mask.shape
    out = mask.copy()
    b = mask_boundary(mask)
    for y, x in zip(*np.nonzero(b), strict=True):
        y0, y1, x0, x1 = max(0, y - r), min(H, y + r + 1), max(0, x - r), min(W, x + r + 1)
        win_m, win_d = mask[y0:y1, x0:x1], depth[y0:y1, x0:x1]
        inside = win_d[win_m & (win_d > 0)]
        if inside.size == 0:
            continue
        lo, hi = inside.min(), inside.max()
        add = ~win_m & (win_d > 0) & (win_d >= lo) & (win_d <= hi)
        out[y0:y1, x0:x1] |= add
    return out


def test_known_answer_person_against_wall():
    depth = np.full((40, 40), 3.0, np.float32)  # wall at 3 m
    depth[10:30, 10:30] = 1.0  # the person, at 1 m
    mask = np.zeros((40, 40), bool)
    mask[12:28, 12:28] = True  # the network's mask misses a 2-pixel rim
    out = refine_mask(mask, depth, radius_px=5)
    expected = np.zeros_like(mask)
    expected[10:30, 10:30] = True  # exactly the person: the wall is outside the range
    np.testing.assert_array_equal(out, expected)


def test_growth_is_bounded_by_the_radius():
    depth = np.full((40, 60), 2.0, np.float32)  # one flat surface: everything in range
    mask = np.zeros((40, 60), bool)
    mask[15:25, 25:35] = True
    out = refine_mask(mask, depth, radius_px=3)
    expected = np.zeros_like(mask)
    expected[12:28, 22:38] = True
    np.testing.assert_array_equal(out, expected)


def test_parts_without_depth_are_left_alone():
    depth = np.full((40, 40), 2.0, np.float32)
    depth[5:35, 5:35] = 0  # the object has no depth (too close to the sensor)
    mask = np.zeros((40, 40), bool)
    mask[4:36, 4:36] = True  # the mask overlaps the background by one pixel
    np.testing.assert_array_equal(refine_mask(mask, depth, 5), mask)
    # With the paper's literal rule (min_valid_share=0) the background leaks in.
    assert refine_mask(mask, depth, 5, min_valid_share=0).sum() > mask.sum()


def test_empty_mask_and_zero_radius():
    depth = np.ones((10, 10), np.float32)
    empty = np.zeros((10, 10), bool)
    assert not refine_mask(empty, depth).any()
    m = empty.copy()
    m[3:5, 3:5] = True
    np.testing.assert_array_equal(refine_mask(m, depth, radius_px=0), m)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6))
def test_matches_the_literal_reference(seed, r):
    rng = np.random.default_rng(seed)
    H, W = 30, 34
    depth = rng.choice([0.0, 1.0, 1.2, 2.0, 3.5], size=(H, W)).astype(np.float32)
    depth += rng.normal(0, 0.01, (H, W)).astype(np.float32) * (depth > 0)
    mask = np.zeros((H, W), bool)
    y, x = rng.integers(0, H - 8), rng.integers(0, W - 8)
    mask[y : y + rng.integers(3, 12), x : x + rng.integers(3, 12)] = True
    mask[rng.integers(0, H), rng.integers(0, W)] = True  # a stray pixel, a part of its own
    out = refine_mask(mask, depth, r, min_valid_share=0.0)
    np.testing.assert_array_equal(out, _reference(mask, depth, r))
    assert (out >= mask).all()  # only grows


def test_speed_scales_to_full_frames():
    # Not a timing assertion: a full-size frame with a large mask must run vectorised.
    depth = np.random.default_rng(0).uniform(0.5, 4, (480, 640)).astype(np.float32)
    mask = np.zeros((480, 640), bool)
    mask[50:450, 100:400] = True
    out = refine_mask(mask, depth, 5, min_valid_share=0.0)
    assert out.sum() > mask.sum()


@pytest.mark.parametrize("shape", [(10, 10, 1), (5,)])
def test_wrong_shapes_are_refused(shape):
    from nidtools.errors import ShapeError

    with pytest.raises(ShapeError):
        refine_mask(np.zeros(shape, bool), np.zeros(shape, np.float32))
