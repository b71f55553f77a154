import h5py
import numpy as np
import pytest

from nidtools.artifacts import FRAMES_VERSION, FramesReader, FramesWriter, PreprocessedFrame
from nidtools.artifacts.frames import DETECTION_DTYPE
from nidtools.camera import PinholeCamera
from nidtools.errors import ArtifactError

CAM = PinholeCamera(32, 24, 30.0, 31.0, 15.5, 11.5)


def _frame(i, rng):
    det = np.zeros(i % 3, DETECTION_DTYPE)
    det["class_id"] = np.arange(len(det))
    det["confidence"] = 0.5
    det["box_xyxy"] = [1, 2, 3, 4]
    det["dynamic"] = 1
    mask = rng.random((24, 32)) > 0.7
    return PreprocessedFrame(
        index=i,
        timestamp_s=10.0 + i / 30,
        name=f"f{i:03d}",
        color_rgb=rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
        depth_raw_m=rng.uniform(0.5, 4, (24, 32)).astype(np.float32),
        depth_m=rng.uniform(0.5, 4, (24, 32)).astype(np.float32),
        mask_raw=mask,
        mask=mask | (rng.random((24, 32)) > 0.9),
        T_world_cam=None if i == 1 else np.eye(4) + i,
        detections=det,
    )


def _write(path, n=5, seed=0):
    rng = np.random.default_rng(seed)
    frames = [_frame(i, rng) for i in range(n)]
    with FramesWriter(
        path, CAM, {"config_yaml": "x: 1\n", "segmenter": "test"}, compression=1
    ) as w:
        for f in frames:
            w.append(f)
    return frames


def test_round_trip_is_exact(tmp_path):
    path = tmp_path / "frames.h5"
    frames = _write(path)
    with FramesReader(path) as r:
        assert len(r) == 5 and r.camera == CAM
        assert r.config_dict == {"x": 1}
        assert r.has_gt.tolist() == [True, False, True, True, True]
        for a, b in zip(frames, r, strict=True):
            assert b.name == a.name and b.timestamp_s == a.timestamp_s
            for field in ("color_rgb", "depth_raw_m", "depth_m", "mask_raw", "mask"):
                np.testing.assert_array_equal(getattr(b, field), getattr(a, field))
            assert b.mask.dtype == bool
            if a.T_world_cam is None:
                assert b.T_world_cam is None
            else:
                np.testing.assert_array_equal(b.T_world_cam, a.T_world_cam)
            assert len(b.detections) == len(a.detections)
            assert (b.detections["frame"] == a.index).all()
        assert [f.index for f in r.iter_frames(1, None, 2)] == [1, 3]


def test_file_is_chunked_per_frame_and_compressed(tmp_path):
    path = tmp_path / "frames.h5"
    _write(path)
    with h5py.File(path) as h5:  # an independent reader
        assert h5.attrs["format"] == "nidtools.frames"
        assert h5.attrs["format_version"] == FRAMES_VERSION
        assert h5["color"].chunks == (1, 24, 32, 3)
        assert h5["depth"].compression == "gzip"
        assert h5.attrs["num_frames"] == 5
        assert "numpy" in h5.attrs["package_versions"]


def test_a_chunk_deflate_does_not_halve_is_stored_as_it_is(tmp_path):
    path = tmp_path / "frames.h5"
    rng = np.random.default_rng(3)
    frame = _frame(0, rng)
    frame.depth_m[:] = 2.0  # deflates to almost nothing; the random colour does not
    with FramesWriter(path, CAM, {"config_yaml": "x: 1\n"}, compression=1) as w:
        w.append(frame)
    with h5py.File(path) as h5:  # an independent reader decodes both kinds of chunk
        color, depth = h5["color"].id.get_chunk_info(0), h5["depth"].id.get_chunk_info(0)
        assert (color.filter_mask, color.size) == (1, frame.color_rgb.nbytes)
        assert depth.filter_mask == 0 and depth.size < frame.depth_m.nbytes / 10
        # The one line the module docstring gives undoes the colour's Up predictor.
        assert h5["color"].attrs["predictor"] == "up"
        rgb = np.cumsum(h5["color"][0], axis=0, dtype=np.uint8)
        np.testing.assert_array_equal(rgb, frame.color_rgb)
        np.testing.assert_array_equal(h5["depth"][0], frame.depth_m)


def _sensor_frame(i, rng, units=5000.0):
    """A frame as a sensor gives it: smooth colour, depth in whole units."""
    frame = _frame(i, rng)
    yy, xx = np.mgrid[0:24, 0:32]
    frame.color_rgb[:] = ((xx * 5 + yy * 3)[..., None] + [0, 40, 80]).astype(np.uint8)
    for name in ("depth_raw_m", "depth_m"):
        units_k = rng.integers(2500, 20000, (24, 32))
        units_k[rng.random((24, 32)) < 0.1] = 0  # invalid pixels stay 0
        setattr(frame, name, units_k.astype(np.float32) * np.float32(1 / units))
    return frame


def test_sensor_depth_is_stored_in_its_units_and_read_back_bit_for_bit(tmp_path):
    path = tmp_path / "frames.h5"
    rng = np.random.default_rng(5)
    frames = [_sensor_frame(i, rng) for i in range(3)]
    with FramesWriter(path, CAM, {}, compression=1, depth_units_per_m=5000.0) as w:
        for f in frames:
            w.append(f)
    with h5py.File(path) as h5:
        assert h5["depth"].dtype == np.uint16 and h5["depth"].attrs["units_per_metre"] == 5000
        metres = h5["depth"][1].astype(np.float32) * np.float32(1 / 5000)  # the docstring's line
        np.testing.assert_array_equal(metres, frames[1].depth_m)
        # Up-predicted smooth colour deflates well below the raw bytes.
        assert h5["color"].id.get_chunk_info(0).size < frames[0].color_rgb.nbytes / 4
    with FramesReader(path) as r:
        for a, b in zip(frames, r, strict=True):
            for field in ("color_rgb", "depth_raw_m", "depth_m"):
                np.testing.assert_array_equal(getattr(b, field), getattr(a, field))
                assert getattr(b, field).dtype == getattr(a, field).dtype
            np.testing.assert_array_equal(r.read_field("depth", a.index), a.depth_m)
            np.testing.assert_array_equal(r.read_field("color", a.index), a.color_rgb)


def test_depth_off_its_units_is_refused_not_rounded(tmp_path):
    rng = np.random.default_rng(6)
    frame = _sensor_frame(0, rng)
    frame.depth_m[3, 4] += np.float32(1e-5)  # not a whole unit of 1/5000 m
    with (
        pytest.raises(ArtifactError, match="frame 0's depth is not in whole units of 1/5000 m"),
        FramesWriter(tmp_path / "f.h5", CAM, {}, depth_units_per_m=5000.0) as w,
    ):
        w.append(frame)
    assert not (tmp_path / "f.h5").exists()


def test_a_format_1_file_is_still_read(tmp_path):
    # Format 1: colour as is, depth float32 metres, no encoding attributes.
    path = tmp_path / "frames.h5"
    frames = _write(path)
    with h5py.File(path, "a") as h5:
        h5.attrs["format_version"] = 1
        del h5["color"].attrs["predictor"]
        for f in frames:
            h5["color"][f.index] = f.color_rgb
    with FramesReader(path) as r:
        for a, b in zip(frames, r, strict=True):
            np.testing.assert_array_equal(b.color_rgb, a.color_rgb)
            np.testing.assert_array_equal(b.depth_m, a.depth_m)


def test_newer_version_is_refused(tmp_path):
    path = tmp_path / "frames.h5"
    _write(path)
    with h5py.File(path, "a") as h5:
        h5.attrs["format_version"] = FRAMES_VERSION + 1
    with pytest.raises(ArtifactError, match="newer than this nidtools reads"):
        FramesReader(path)


def test_foreign_files_are_refused(tmp_path):
    foreign = tmp_path / "other.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = 1
    with pytest.raises(ArtifactError, match=r"is not a nidtools\.frames artifact"):
        FramesReader(foreign)
    text = tmp_path / "frames.txt"
    text.write_text("hello")
    with pytest.raises(ArtifactError, match="not an HDF5 file"):
        FramesReader(text)
    with pytest.raises(ArtifactError, match="does not exist"):
        FramesReader(tmp_path / "missing.h5")


def test_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "frames.h5"
    _write(path, n=2, seed=1)
    before = path.read_bytes()
    rng = np.random.default_rng(0)
    with pytest.raises(RuntimeError), FramesWriter(path, CAM, {}) as w:
        w.append(_frame(0, rng))
        raise RuntimeError("interrupted")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames.h5"]  # no temporary left


def test_wrong_frame_shape_is_refused(tmp_path):
    from nidtools.errors import ShapeError

    f = _frame(0, np.random.default_rng(0))
    f.depth_m = np.zeros((10, 10), np.float32)
    with (
        pytest.raises(ShapeError, match="depth_m has shape"),
        FramesWriter(tmp_path / "f.h5", CAM, {}) as w,
    ):
        w.append(f)
    assert not (tmp_path / "f.h5").exists()


def test_slam_reads_what_the_content_hash_covers_and_no_more(tmp_path):
    """``read(i, raw=False)``: the hashed images as ``reader[i]`` has them, the raw
    depth and mask not read (None); such a frame cannot be written back."""
    from nidtools.artifacts.frames import HASHED

    path = tmp_path / "frames.h5"
    _write(path)
    assert HASHED == ("color", "depth", "mask")
    with FramesReader(path) as r:
        for i in range(len(r)):
            whole, slim = r[i], r.read(i, raw=False)
            assert slim.depth_raw_m is None and slim.mask_raw is None
            for field in ("color_rgb", "depth_m", "mask"):
                np.testing.assert_array_equal(getattr(slim, field), getattr(whole, field))
            if whole.T_world_cam is None:
                assert slim.T_world_cam is None
            else:
                np.testing.assert_array_equal(slim.T_world_cam, whole.T_world_cam)
            assert (slim.index, slim.name, slim.timestamp_s) == (i, whole.name, whole.timestamp_s)
    with (
        pytest.raises(ArtifactError, match="no raw depth or mask"),
        FramesWriter(tmp_path / "back.h5", CAM, {}) as w,
    ):
        w.append(slim)


@pytest.mark.parametrize("compression", [0, 1])
def test_every_frame_carries_the_hash_of_what_slam_reads(tmp_path, compression):
    from nidtools.artifacts.frames import content_hash

    path = tmp_path / "frames.h5"
    rng = np.random.default_rng(0)
    frames = [_frame(i, rng) for i in range(4)]
    with FramesWriter(path, CAM, {"config_yaml": "x: 1\n"}, compression=compression) as w:
        for f in frames:
            w.append(f)
    with FramesReader(path) as r:
        assert r.content_hashes is not None and r.content_hashes.shape == (4, 16)
        for f, h in zip(frames, r.content_hashes, strict=True):
            images = {"color": f.color_rgb, "depth": f.depth_m, "mask": f.mask.astype(np.uint8)}
            np.testing.assert_array_equal(h, content_hash(images))
        assert len({bytes(h) for h in r.content_hashes}) == 4


def test_a_file_damaged_under_a_reader_names_the_file_and_frame(tmp_path):
    path = tmp_path / "frames.h5"
    _write(path, n=5)
    reader = FramesReader(path)
    try:
        with h5py.File(path, "r") as h5:
            info = h5["mask"].id.get_chunk_info(3)
        assert info.filter_mask == 0  # deflated (random depth is stored as it is)
        with open(path, "r+b") as fh:  # the chunk's compressed bytes overwritten
            fh.seek(info.byte_offset)
            fh.write(b"\x00" * 64)
        with pytest.raises(ArtifactError, match=r"cannot read frame 3 of .*frames\.h5: the file"):
            reader[3]
    finally:
        reader.close()


def test_write_errors_are_one_line_with_the_os_reason(tmp_path):
    import errno
    import os

    from nidtools.artifacts.base import write_error

    hdf5 = OSError(
        errno.ENOSPC,
        "Can't write unprocessed chunk data (file write failed: time = Thu Dec 17 2026\n"
        ", filename = 'x', errno = 28, error message = 'No space left on device')",
    )
    assert str(write_error(tmp_path / "f.h5", hdf5)) == (
        f"cannot write {tmp_path / 'f.h5'}: {os.strerror(errno.ENOSPC)}"
    )
    bare = OSError("Can't write data (errno = 28, error message = 'No space left')")
    assert str(write_error(tmp_path / "f.h5", bare)).endswith(os.strerror(errno.ENOSPC))
