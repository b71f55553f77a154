"""``nid export``: a slam run's static scene for Gaussian-splatting and NeRF trainers.

A run folder (``ckpt.pt``, ``log.jsonl``, the ``frames.h5`` it was made from, and
``masks.h5`` / ``inpainted.h5`` where slam saved them) becomes a training set. It holds
the images, a mask per image of the pixels the trainer must ignore (the people and
other moving objects), metric depth, and the poses and intrinsics in the trainer's own
format:

* ``nerfstudio``: ``transforms.json`` as nerfstudio's ``nerfstudio-data`` parser reads it
  (:mod:`.formats`);
* ``colmap``: a text sparse model ``sparse/0/{cameras,images,points3D}.txt`` beside
  ``images/``, as COLMAP, gsplat's and 3DGS's readers take it.

Poses are in ``traj.txt``'s frame (the ground truth's where the frames had one). Which
frames are exported: the keyframes by default, every n-th tracked frame, or all. Frames
whose track was lost and not recovered are never exported.
"""

from __future__ import annotations

from nidtools.export.run import ExportSummary, export_run

__all__ = ["ExportSummary", "export_run"]
