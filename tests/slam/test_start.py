"""How a run starts: the first frame's map round goes out before the tracking side's
first compiled loops run, the first frame's inputs equal every other frame's, and the
loops the next frames run are loaded while the first map is built, changing nothing."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from nidtools.artifacts.frames import FramesReader
from nidtools.config import resolve_config
from nidtools.slam.alignment import frame_depth
from nidtools.slam.system import SlamSystem
from nidtools.slam.tracking import tracker as tracking
from tests.helpers.slam_frames import FAST, make_frames


@pytest.fixture(scope="module")
def walking_frames(tmp_path_factory):
    """frames.h5 of 8 synthetic frames with two people walking (segmenter masks)."""
    return make_frames(tmp_path_factory.mktemp("walking"), actors=2, frames=8)


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_the_first_frames_numpy_inputs_equal_the_compiled_loops(dtype):
    """The same arrays bit for bit (signed zeros, non-finite and negative values, a
    float64 past float32's range) from either path of :meth:`FrameInputs.of`."""
    rng = np.random.default_rng(2)
    depth = (rng.normal(size=(48, 64)) * 3).astype(dtype)
    depth[0, :4] = [np.nan, np.inf, -np.inf, -0.0]
    if dtype == np.float64:
        depth[0, 4] = 1e300
    mask = rng.random(depth.shape) < 0.3
    kernel_depth = frame_depth.kernel_dtype(depth)
    want = frame_depth.measured_and_masked(kernel_depth, mask)
    got = frame_depth.measured_and_masked_numpy(kernel_depth, mask)
    for a, b in zip(got, want, strict=True):
        assert a.dtype == b.dtype == np.float32
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.signbit(a), np.signbit(b))


class _Recorder:
    """Wraps an object, logging the calls of the named methods (and of ``result`` on
    what ``round`` returns) in ``log``."""

    def __init__(self, inner, names, log):
        self._inner, self._names, self._log = inner, names, log

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        if name not in self._names:
            return attr

        def call(*args, **kwargs):
            self._log.append(name)
            out = attr(*args, **kwargs)
            if name == "round":
                inner_result = out.result

                def result():
                    self._log.append("wait")
                    return inner_result()

                out.result = result
            return out

        return call


def test_the_first_round_is_sent_before_the_view_and_waited_for_after_it(synth_frames, monkeypatch):
    """The first frame's view (its pyramid: the process's first compiled loops, numba's
    start-up with them) is made while the map is built from the frame, not before; the
    frame still returns with its map built."""
    cfg = resolve_config(overrides=FAST)
    log: list[str] = []
    with FramesReader(synth_frames) as reader:
        system = SlamSystem(reader.camera, cfg.slam)
        system.map = _Recorder(system.map, {"create", "add_keyframe", "round"}, log)
        system.frontend = _Recorder(system.frontend, {"view", "add_keyframe"}, log)
        compiled = []
        of = tracking.FrameInputs.of.__func__
        monkeypatch.setattr(
            tracking.FrameInputs,
            "of",
            classmethod(
                lambda cls, *a, **k: compiled.append(k.get("compiled", True)) or of(cls, *a, **k)
            ),
        )
        first = system.process(reader[0])
        second = system.process(reader[1])
    assert log[: log.index("wait") + 1] == [
        "create", "add_keyframe", "round", "view", "add_keyframe", "wait",
    ]  # fmt: skip
    assert first.map_reply.done and first.keyframe
    # numpy's passes for the first frame's inputs; the warm-up's, then the second's
    assert compiled == [False, True, True]
    assert second.T_world_cam is not None


def _track_all(frames, warm_up: bool) -> list[np.ndarray]:
    cfg = resolve_config(overrides=FAST)
    with FramesReader(frames) as reader:
        system = SlamSystem(reader.camera, cfg.slam)
        if not warm_up:
            system.tracker.warm_up = lambda *args: None
        results = [system.process(reader[i]) for i in range(len(reader))]
    assert all(r.T_world_cam is not None for r in results)
    return [r.T_world_cam for r in results] + [r.mask for r in results if r.mask is not None]


def test_the_warm_up_changes_no_pose_and_no_mask(walking_frames):
    """Tracking, motion masks and inpainting run on the first frame and are dropped:
    poses and masks of every frame the same bit for bit as without the warm-up."""
    with_it, without = _track_all(walking_frames, True), _track_all(walking_frames, False)
    assert len(with_it) == len(without) > 8  # poses, and masks (people walk in the view)
    for a, b in zip(with_it, without, strict=True):
        np.testing.assert_array_equal(a, b)


_FIRST_CALLS = textwrap.dedent(
    """
    import sys
    import numba.core.dispatcher as dispatcher
    from nidtools.artifacts.frames import FramesReader
    from nidtools.config import resolve_config
    from nidtools.slam.system import SlamSystem

    cfg = resolve_config(overrides=sys.argv[2:])
    with FramesReader(sys.argv[1]) as reader:
        system = SlamSystem(reader.camera, cfg.slam)
        system.process(reader[0])
        loaded = []
        first_call = dispatcher.Dispatcher._compile_for_args

        def record(self, *args, **kwargs):
            loaded.append(self.py_func.__qualname__)
            return first_call(self, *args, **kwargs)

        dispatcher.Dispatcher._compile_for_args = record
        for i in (1, 2, 3):
            system.process(reader[i])
    print(",".join(loaded))
    """
)


def test_frames_after_the_first_load_no_compiled_loop(walking_frames):
    """In a new process, the frames after the first call no compiled loop for the first
    time (which loads its machine code: 60-90 ms on the second frame at 640x480, frames
    dropped at the sensor's rate)."""
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_CALLS, str(walking_frames), *FAST],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == ""
