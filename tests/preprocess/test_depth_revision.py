import numpy as np

from nidtools.preprocess.depth_revision import revise_depth


def test_horizontal_step_zeroes_the_far_pixel_next_to_the_edge():
    d = np.ones((4, 8), np.float32)
    d[:, 4:] = 2.0  # depth jumps 1 -> 2 m between columns 3 and 4
    out = revise_depth(d, tau1_m=0.1)
    expected = d.copy()
    expected[:, 4] = 0  # the next pixel in the gradient direction, behind the edge
    np.testing.assert_array_equal(out, expected)


def test_step_down_zeroes_the_far_pixel_on_the_other_side():
    d = np.full((4, 8), 2.0, np.float32)
    d[:, 4:] = 1.0
    out = revise_depth(d, tau1_m=0.1)
    expected = d.copy()
    expected[:, 3] = 0
    np.testing.assert_array_equal(out, expected)


def test_vertical_step_and_threshold_is_strict():
    d = np.ones((6, 5), np.float32)
    d[3:] = 1.5
    out = revise_depth(d, tau1_m=0.5)  # a jump of exactly tau1 is kept
    np.testing.assert_array_equal(out, d)
    out = revise_depth(d, tau1_m=0.49)
    expected = d.copy()
    expected[3] = 0
    np.testing.assert_array_equal(out, expected)


def test_smooth_slope_and_holes_are_kept():
    d = np.tile(np.linspace(1.0, 2.0, 20, dtype=np.float32), (5, 1))  # 0.053 m per pixel
    d[2, 10] = 0  # a hole: jumps to invalid depth are not gradients
    out = revise_depth(d, tau1_m=0.1)
    np.testing.assert_array_equal(out, d)


def test_range_clipping():
    d = np.array([[0.05, 0.5, 3.0, 9.0]], np.float32)
    out = revise_depth(d, tau1_m=100.0, min_depth_m=0.1, max_depth_m=8.0)
    np.testing.assert_array_equal(out, [[0, 0.5, 3.0, 0]])


def test_single_outlier_pixel_is_removed_not_its_neighbours():
    d = np.ones((5, 5), np.float32)
    d[2, 2] = 3.0  # a flying pixel behind the surface
    out = revise_depth(d, tau1_m=0.1)
    expected = d.copy()
    expected[2, 2] = 0
    np.testing.assert_array_equal(out, expected)
