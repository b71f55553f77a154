"""Thread budget: affinity, cgroup quota and OMP_NUM_THREADS, and holding libraries to it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from nidtools import threads
from nidtools.config import resolve_config
from nidtools.errors import ConfigError


def test_available_cpus_is_the_affinity_mask(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(threads, "_cgroup_quota_cpus", lambda: None)
    assert threads.available_cpus() == len(os.sched_getaffinity(0))


def test_omp_num_threads_and_a_cgroup_quota_cap_it(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.setattr(threads, "_cgroup_quota_cpus", lambda: None)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert threads.available_cpus() == 2
    monkeypatch.setenv("OMP_NUM_THREADS", "junk")
    assert threads.available_cpus() == 4
    monkeypatch.setattr(threads, "_cgroup_quota_cpus", lambda: 3)
    assert threads.available_cpus() == 3


@pytest.mark.parametrize(
    "text, cpus", [("max 100000\n", None), ("200000 100000\n", 2), ("150000 100000", 2), ("", None)]
)
def test_cgroup_quota_is_read_and_rounded_up(tmp_path, text, cpus):
    path = tmp_path / "cpu.max"
    path.write_text(text)
    assert threads._cgroup_quota_cpus(path) == cpus
    assert threads._cgroup_quota_cpus(tmp_path / "missing") is None


def test_resolve_threads(monkeypatch, caplog):
    monkeypatch.setattr(threads, "available_cpus", lambda: 2)
    assert threads.resolve_threads(0) == 2
    assert threads.resolve_threads(1) == 1
    with caplog.at_level("WARNING", logger="nidtools"):
        assert threads.resolve_threads(4) == 4
    assert "may use 2 CPU" in caplog.text
    with pytest.raises(ConfigError):
        threads.resolve_threads(-1)


def test_limit_threads_holds_torch_opencv_and_blas_to_the_budget():
    # In a fresh process: the limits are process-wide.
    code = (
        "import numpy, torch, cv2\n"
        "from threadpoolctl import threadpool_info\n"
        "from nidtools.threads import limit_threads\n"
        "limit_threads(1)\n"
        "print(torch.get_num_threads(), cv2.getNumThreads(),"
        " max(p['num_threads'] for p in threadpool_info()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    torch_n, cv_n, pool_n = map(int, out.stdout.split())
    assert torch_n == 1 and cv_n <= 1 and pool_n == 1


def test_the_launcher_makes_idle_openmp_workers_sleep():
    code = "import os, nidtools.cli.main; print(os.environ.get('OMP_WAIT_POLICY'))"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == "PASSIVE"


@pytest.mark.slow
def test_one_thread_is_one_thread_and_two_add_only_the_named_helpers(tmp_path, monkeypatch):
    """``--threads 1``: no stage starts a thread (reading, deflating, PNGs and the map all
    on the caller's); with 2, only the helpers the README names."""
    import threading

    from nidtools.mesh import extract_mesh
    from nidtools.preprocess import run_preprocess
    from nidtools.slam import run_slam
    from nidtools.synth import run_synth
    from tests.helpers.slam_frames import FAST

    started: list[str] = []
    real_start = threading.Thread.start

    def start(self):
        started.append(self.name)
        return real_start(self)

    monkeypatch.setattr(threading.Thread, "start", start)

    def stages(n: int) -> list[str]:
        root = tmp_path / f"t{n}"
        cfg = resolve_config(
            ["tum"],
            overrides=[
                *FAST,
                "synth.frames=6",
                "synth.width=96",
                "synth.height=72",
                "synth.actors=1",
                "preprocess.segmenter=masks",
                f"preprocess.masks.dir={root / 'seq' / 'masks'}",
                f"preprocess.threads={n}",
                f"slam.threads={n}",
                f"mesh.threads={n}",
            ],
        )
        started.clear()
        run_synth(root / "seq", cfg, progress=False, threads=n)
        run_preprocess(root / "seq", root / "pre", cfg, progress=False)
        run_slam(
            root / "pre" / "frames.h5",
            root / "run",
            cfg,
            progress=False,
            save_inpainted=True,
            save_masks=True,
        )
        extract_mesh(root / "run" / "ckpt.pt", root / "run" / "mesh.ply", cfg.mesh)
        return list(started)

    assert stages(1) == []
    helpers = {name.rsplit("_", 1)[0] for name in stages(2)}
    # synth's PNG encoder, preprocess's reader and deflater, the mapping process's queues
    assert helpers <= {"nid-png", "nid-prefetch", "nid-deflate", "QueueFeederThread"}
    assert {"nid-png", "nid-prefetch", "nid-deflate"} <= helpers
