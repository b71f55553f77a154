"""The constant-velocity motion model, in time: frames dropped between two tracked ones
(``slam.pace: realtime``) scale the last motion to the gap."""

import numpy as np

from nidtools.geometry import se3_exp
from nidtools.slam.tracking.motion_model import MotionModel

XI = np.array([0.02, -0.01, 0.015, 0.03, -0.05, 0.02])  # (translation, rotation) per frame
DT = 1 / 30


def _model(t0: float = 10.0) -> tuple[MotionModel, np.ndarray]:
    m = MotionModel()
    T0 = se3_exp(np.array([0.5, 0.1, -0.2, 0.1, 0.2, -0.3]))
    T1 = T0 @ se3_exp(XI)
    m.accept(T0, t0)
    m.accept(T1, t0 + DT)
    return m, T1


def test_consecutive_frames_keep_the_plain_constant_velocity_guess():
    """The gaps' jitter (TUM's timestamps) leaves the guess as it was, to the bit."""
    m, _ = _model()
    for jitter in (0.0, 0.004, -0.006):
        m.at(10.0 + 2 * DT + jitter)
        plain = MotionModel()
        plain.prev, plain.velocity = m.prev, m.velocity
        np.testing.assert_array_equal(m.predict(), plain.predict())


def test_frames_dropped_in_between_scale_the_motion_to_the_gap():
    m, T1 = _model()
    for frames in (3, 6):
        m.at(10.0 + DT + frames * DT)
        np.testing.assert_allclose(m.predict(), T1 @ se3_exp(frames * XI), atol=1e-9)


def test_no_timestamps_or_no_gap_known_gives_the_plain_guess():
    m = MotionModel()
    m.accept(np.eye(4))
    m.accept(se3_exp(XI))
    m.at(5.0)
    np.testing.assert_allclose(m.predict(), se3_exp(XI) @ se3_exp(XI), atol=1e-12)


def test_a_lost_frame_keeps_the_velocity_and_a_second_holds_the_camera_still():
    """Lost frames take the guess as their pose; a velocity carried through many of them
    would run the track away, so from the second in a row the model predicts no motion,
    and a trusted frame brings the constant velocity back."""
    m, T1 = _model()
    m.at(10.0 + 2 * DT)
    guess = m.predict()
    m.accept(guess, 10.0 + 2 * DT)
    m.note_lost(True)
    m.at(10.0 + 3 * DT)
    np.testing.assert_allclose(m.predict(), T1 @ se3_exp(2 * XI), atol=1e-9)  # kept
    second = m.predict()
    m.accept(second, 10.0 + 3 * DT)
    m.note_lost(True)
    for frames in (4, 9):
        m.at(10.0 + frames * DT)
        np.testing.assert_allclose(m.predict(), second, atol=1e-12)  # held
    T_found = second @ se3_exp(XI)
    m.accept(T_found, 10.0 + 4 * DT)
    m.note_lost(False)
    assert m.lost_run == 0
    m.at(10.0 + 5 * DT)
    np.testing.assert_allclose(m.predict(), T_found @ se3_exp(XI), atol=1e-9)
