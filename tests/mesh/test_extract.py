"""Culling of extracted meshes: what no camera saw goes."""

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import MeshConfig
from nidtools.mesh.extract import seen_vertices

CAM = PinholeCamera(64, 48, 40.0, 40.0, 31.5, 23.5)


def test_frustum_and_visibility_culling():
    T = np.eye(4)  # camera at the origin looking along +z
    verts = np.array(
        [
            [0.0, 0.0, 2.0],  # in view, on the measured surface
            [0.0, 0.0, 3.0],  # in view, behind the measured surface at 2 m
            [0.0, 0.0, -1.0],  # behind the camera
            [5.0, 0.0, 2.0],  # outside the image
            [0.0, 0.0, 9.0],  # past max depth
        ]
    )
    cfg = MeshConfig(max_depth_m=6.0, visibility_margin_m=0.05)
    frustum = seen_vertices(verts, {0: T}, CAM, cfg, None, 8)
    assert frustum.tolist() == [True, True, False, False, False]
    depth = {0: np.full((6, 8), 2.0, np.float16)}  # a wall at 2 m, stored at 1/8 resolution
    visible = seen_vertices(verts, {0: T}, CAM, cfg, depth, 8)
    assert visible.tolist() == [True, False, False, False, False]
    # A second camera that sees past the wall's edge keeps what it saw.
    T2 = np.eye(4)
    T2[:3, 3] = [0.0, 0.0, 2.5]
    depth2 = {0: depth[0], 1: np.full((6, 8), 0.5, np.float16)}
    both = seen_vertices(verts, {0: T, 1: T2}, CAM, cfg, depth2, 8)
    assert both.tolist() == [True, True, False, False, False]
