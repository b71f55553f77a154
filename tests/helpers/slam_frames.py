"""A fast slam config, and the helper that makes small synthetic frames files."""

from __future__ import annotations

from pathlib import Path

from nidtools.config import resolve_config
from nidtools.preprocess import run_preprocess
from nidtools.synth import run_synth

#: Small enough for the test suite: fewer samples, rays and iterations than the defaults.
FAST = [
    "slam.render.n_strat=16",
    "slam.render.n_surf=8",
    "slam.mapping.n_rays=300",
    "slam.mapping.iters=3",
    "slam.mapping.first_iters=40",
    "slam.checkpoint_every=1000",
    "mesh.voxel_m=0.04",
]


def make_frames(
    root: Path,
    seed: int = 0,
    frames: int = 16,
    actors: int = 0,
    width: int = 160,
    height: int = 120,
) -> Path:
    """Synthesise ``root/seq`` and preprocess it into ``root/pre/frames.h5``.

    With actors, they walk close to the camera (the synth-walking regime) and the
    generator's masks are the segmentation.
    """
    overrides = [
        f"synth.frames={frames}",
        f"synth.width={width}",
        f"synth.height={height}",
        f"synth.actors={actors}",
        f"synth.seed={seed}",
        "synth.actor_distance_m=[1.0, 1.4]",
        f"preprocess.segmenter={'masks' if actors else 'none'}",
    ]
    if actors:
        overrides.append(f"preprocess.masks.dir={root / 'seq' / 'masks'}")
    cfg = resolve_config(["tum"], overrides=overrides)
    run_synth(root / "seq", cfg, progress=False)
    run_preprocess(root / "seq", root / "pre", cfg, progress=False)
    return root / "pre" / "frames.h5"
