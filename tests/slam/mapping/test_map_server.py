"""The map in a process of its own gives the same map as in this one, and fails loudly."""

import numpy as np
import pytest
import torch

from nidtools.camera import PinholeCamera
from nidtools.config import resolve_config
from nidtools.slam.mapping import map_server
from nidtools.slam.mapping.map_server import LocalMap, MappingError, RoundRequest
from nidtools.slam.mapping.remote_map import RemoteMap

CAM = PinholeCamera(64, 48, 52.5, 52.5, 31.5, 23.5)


def _view(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A textured wall 1.5-2 m in front of the camera."""
    rng = np.random.default_rng(seed)
    _, u = np.mgrid[0:48, 0:64]
    depth = (1.5 + 0.5 * u / 64).astype(np.float32)
    color = (rng.integers(0, 255, (48, 64, 3))).astype(np.uint8)
    return color, depth


def _script(m):
    """The same requests to either kind of map; returns the round results and state."""
    cfg_poses = [np.eye(4), np.eye(4)]
    cfg_poses[1][0, 3] = 0.05
    m.create(np.array([-1.5, -1.2, 0.0]), np.array([1.5, 1.2, 2.5]))
    for k in (0, 1):
        m.add_keyframe(k, *_view(k))
    seen = []
    first = m.round(
        RoundRequest([(0, cfg_poses[0], False)], None, 8, first=True),
        progress=lambda done, total: seen.append((done, total)),
    ).result()
    color, depth = _view(7)
    later = [
        m.round(
            RoundRequest(
                [(0, cfg_poses[0], False), (1, cfg_poses[1], True)],
                (color, depth, cfg_poses[1]),
                3,
                grow=(np.array([-1.6, -1.2, 0.0]), np.array([1.5, 1.3, 2.5])) if i == 1 else None,
            ),
        )
        for i in range(3)
    ]
    results = [first, *[r.result() for r in later]]
    return results, m.state().result(), seen


@pytest.fixture
def cfg():
    return resolve_config(
        overrides=["slam.render.n_strat=8", "slam.render.n_surf=4", "slam.mapping.n_rays=64"]
    ).slam


def test_a_mapping_process_gives_the_same_map_as_this_process(cfg):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        local, local_state, local_seen = _script(LocalMap(CAM, cfg))
    finally:
        torch.set_num_threads(threads)
    remote_map = RemoteMap(CAM, cfg, threads=1)
    try:
        remote, remote_state, remote_seen = _script(remote_map)
    finally:
        remote_map.close()
    assert [r.stats.depth_l1_m for r in local] == [r.stats.depth_l1_m for r in remote]
    for key in ("map", "optimizer"):
        a, b = local_state[key], remote_state[key]
        flat_a = a if key == "map" else {i: s for i, s in a["state"].items()}
        flat_b = b if key == "map" else {i: s for i, s in b["state"].items()}
        assert flat_a.keys() == flat_b.keys()
        for k in flat_a:
            va, vb = flat_a[k], flat_b[k]
            for x, y in (
                zip(va.values(), vb.values(), strict=True) if isinstance(va, dict) else [(va, vb)]
            ):
                assert torch.equal(x, y)
    assert local_state["map_geometry"] == remote_state["map_geometry"]  # the grow happened
    assert local_seen == remote_seen and local_seen[-1] == (8, 8)
    assert remote_map.peak_rss_mb > 0


def test_kept_sampling_weights_give_the_same_map(cfg, monkeypatch):
    """The server keeps the last keyframes' valid pixels and sampling weights: the same
    map and optimiser as with none kept, and a keyframe's images replaced are sampled
    anew."""
    states = []
    for kept in (0, 1, 12):
        monkeypatch.setattr(map_server, "SAMPLING_CACHE", kept)
        m = LocalMap(CAM, cfg)
        states.append(_script(m)[1])
        assert len(m.server._sampling) == min(kept, 2)
    for state in states[1:]:
        for a, b in zip(states[0]["map"].values(), state["map"].values(), strict=True):
            assert torch.equal(a, b)
        for i, s in states[0]["optimizer"]["state"].items():
            for key in ("exp_avg", "exp_avg_sq"):
                assert torch.equal(s[key], state["optimizer"]["state"][i][key])
    server = m.server
    color, depth = _view(3)
    depth[:, :20] = 0
    server.add_keyframe(1, color, depth)
    source = server._keyframe_source(1, np.eye(4), False)
    np.testing.assert_array_equal(source.valid_flat, np.flatnonzero(depth.reshape(-1) > 0))
    assert source.cdf is not None and source.cdf.size == source.valid_flat.size


def test_an_error_in_the_mapping_process_is_raised_here(cfg):
    m = RemoteMap(CAM, cfg, threads=1)
    try:
        m.create(np.zeros(3), np.ones(3))
        bad = m.round(RoundRequest([(5, np.eye(4), False)], None, 2))
        with pytest.raises(MappingError, match="KeyError"):
            bad.result()
        assert m.state().result()["map"] is not None  # it goes on serving
    finally:
        m.close()


def test_a_dead_mapping_process_is_an_error_not_a_hang(cfg):
    m = RemoteMap(CAM, cfg, threads=1)
    try:
        m.state().result()
        m._process.kill()
        m._process.join()
        # The memory it was last seen at, though no wait read it while it ran (a
        # process forked ready answers at once).
        with pytest.raises(MappingError, match=r"killed \(SIGKILL\) at \d+ MB of memory"):
            m.state().result()
    finally:
        m.close()
    m.close()  # twice is fine
