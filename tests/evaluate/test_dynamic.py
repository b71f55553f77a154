"""Dynamic-scene metrics on constructed cases."""

import numpy as np
import pytest

from nidtools.evaluate.dynamic import actor_vertex_share


def test_actor_check_on_known_vertices(tmp_path):
    actors = tmp_path / "actors.txt"
    actors.write_text("# t id x y z h r\n0.0 0 1.0 0.0 0.0 1.7 0.2\n0.1 0 2.0 0.0 0.0 1.7 0.2\n")
    v = np.array(
        [[1.0, 0.0, 1.0], [1.5, 0.05, 0.5], [1.0, 0.28, 1.2], [1.0, 0.0, 0.05], [3.0, 0.0, 1.0]]
    )
    # body, between two positions (not on the path), within the margin, floor, far away
    assert actor_vertex_share(v, actors) == pytest.approx(2 / 5)
