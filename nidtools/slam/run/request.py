"""What a ``nid slam`` call is asked to do (:class:`SlamRequest`), as one value the run's
parts read, in place of a dozen parameters handed down."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nidtools.config import Config
from nidtools.slam.run.observers import FrameObserver
from nidtools.slam.run.pace import FrameChoice


@dataclass(frozen=True)
class SlamRequest:
    """One ``nid slam`` call, as given (:func:`~nidtools.slam.run.pipeline.run_request`)."""

    frames_path: Path
    """``frames.h5`` from ``nid preprocess``."""
    out_dir: Path
    """Where ``traj.txt``, ``ckpt.pt`` and ``log.jsonl`` go."""
    config: Config
    resume: Path | None = None
    """A checkpoint of the same sequence and config to continue from."""
    deterministic: bool = False
    """Deterministic torch algorithms (a run is reproducible without them)."""
    progress: bool = True
    overwrite: bool = False
    """Replace an earlier run in ``out_dir``
    (:func:`~nidtools.slam.run.plan.clear_earlier_run`); without it, and without
    ``resume``, such a folder is refused."""
    end: int | None = None
    """One past the last frame to process, as ``dataset.end`` in preprocess (then
    checkpoint and return); a resumed run goes on from its checkpoint to it."""
    save_inpainted: bool = False
    """Also write ``inpainted.h5`` (:func:`~nidtools.slam.run.outputs.inpainted_writer`)."""
    save_masks: bool = False
    """Also write ``masks.h5``, the dynamic masks used for this call's frames (segmenter
    and motion parts apart; :mod:`nidtools.artifacts.masks`)."""
    observers: tuple[FrameObserver, ...] = ()
    """Watch every tracked frame and commit their own files with the run's (``nid slam
    --record``'s recording); their files are listed in the summary's ``written``."""
    frame_choice: FrameChoice | None = None
    """With ``slam.pace: realtime``, the frames to track, fixed in advance instead of by
    the sensor's clock (a replay, ``bench/bench_drops.py``)."""
