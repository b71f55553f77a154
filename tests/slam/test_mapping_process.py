"""The mapping process started early: light to import, taken by the run, or stopped."""

import subprocess
import sys

import numpy as np

from nidtools.camera import PinholeCamera
from nidtools.config import SlamConfig
from nidtools.slam import mapping_process
from nidtools.slam.map_server import RemoteMap


def test_the_module_imports_neither_torch_nor_numpy():
    code = (
        "import sys, nidtools.slam.mapping_process; "
        "print(sorted(m for m in ('torch', 'numpy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_process_started_early_is_taken_by_the_map_and_serves():
    mapping_process.start_early()
    early = mapping_process._early
    assert early is not None and early[0].is_alive()
    cam = PinholeCamera(32, 24, 30.0, 30.0, 15.5, 11.5)
    remote = RemoteMap(cam, SlamConfig(), process=mapping_process.take())
    try:
        assert remote._process is early[0] and mapping_process.take() is None
        remote.create(np.zeros(3), np.ones(3)).result()
        assert "coarse" in remote.state().result()["map_geometry"]
    finally:
        remote.close()
    assert not early[0].is_alive()


def test_an_early_process_no_run_takes_is_stopped():
    mapping_process.start_early()
    process = mapping_process._early[0]
    mapping_process.discard()
    assert not process.is_alive() and process.exitcode == 0
    mapping_process.discard()  # nothing left: a no-op
