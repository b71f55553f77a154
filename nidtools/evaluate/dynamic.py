"""Dynamic-scene metrics against the exact ground truth of a ``nid synth`` sequence.

* :func:`inpainting_metrics`: an ``inpainted.h5`` (``nid slam --save-inpainted``)
  against the generator's actor-free renders (``static/rgb``, ``static/depth``): the
  share of masked pixels filled, the median depth error and the colour PSNR on the
  filled pixels.
* :func:`actor_vertex_share`: the share of a mesh's vertices within a margin of an
  actor's body at any time of the sequence (``actors.txt``) — actor geometry that
  leaked into the map. The floor under the actors' feet does not count.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from nidtools.errors import EvaluationError


@dataclass(frozen=True)
class InpaintingMetrics:
    frames: int
    """Frames with a dynamic mask."""
    filled_share: float
    """Mean over those frames of the share of masked pixels that were filled."""
    depth_median_error_cm: float
    psnr_db: float


def inpainting_metrics(
    inpainted_h5: Path, sequence_dir: Path, depth_scale: float = 5000.0
) -> InpaintingMetrics:
    """Inpainted frames against the actor-free ground truth of a synthetic sequence."""
    from nidtools.artifacts import FramesReader

    seq = Path(sequence_dir)
    fills, errors, sq = [], [], []
    with FramesReader(inpainted_h5) as r:
        for f in r:
            assert f.mask_raw is not None  # read whole
            if not f.mask_raw.any():
                continue
            filled = f.mask_raw & ~f.mask
            fills.append(filled.sum() / f.mask_raw.sum())
            gt_d = cv2.imread(str(seq / "static" / "depth" / f"{f.name}.png"), cv2.IMREAD_UNCHANGED)
            gt_c = cv2.imread(str(seq / "static" / "rgb" / f"{f.name}.png"))
            if gt_d is None or gt_c is None:
                raise EvaluationError(f"{seq} has no actor-free ground truth for frame {f.name}")
            gt_depth_m = gt_d / depth_scale
            ok = filled & (gt_depth_m > 0)
            errors.append(np.abs(f.depth_m[ok] - gt_depth_m[ok]))
            sq.append(
                ((f.color_rgb[ok].astype(float) - gt_c[:, :, ::-1][ok].astype(float)) ** 2).mean(1)
            )
    if not fills:
        raise EvaluationError(f"{inpainted_h5} has no frame with a dynamic mask")
    err, sq_all = np.concatenate(errors), np.concatenate(sq)
    psnr = 10 * np.log10(255**2 / sq_all.mean()) if sq_all.size else float("nan")
    return InpaintingMetrics(
        frames=len(fills),
        filled_share=float(np.mean(fills)),
        depth_median_error_cm=100 * float(np.median(err)) if err.size else float("nan"),
        psnr_db=float(psnr),
    )


def actor_vertex_share(
    vertices: np.ndarray, actors_txt: Path, margin_m: float = 0.1, floor_m: float = 0.12
) -> float:
    """Share of (V, 3) world vertices within ``margin_m`` of an actor's body at any time.

    An actor at floor point (x, y, z) with height h and radius r occupies the upright
    cylinder of radius r over [z, z + h] (its capsule and head fit inside); vertices
    lower than ``floor_m`` (the floor under its feet) are not counted.
    """
    v = np.asarray(vertices, dtype=np.float64)
    rows = [
        ln.split()
        for ln in Path(actors_txt).read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    if not rows or len(v) == 0:
        return 0.0
    states = np.unique(
        np.round(np.array([[float(c) for c in row[2:7]] for row in rows]), 4), axis=0
    )
    near = np.zeros(len(v), dtype=bool)
    above = v[:, 2] > floor_m
    for x, y, z, h, r in states:
        near |= (
            above
            & (v[:, 2] < z + h + margin_m)
            & (np.hypot(v[:, 0] - x, v[:, 1] - y) < r + margin_m)
        )
    return float(near.mean())
