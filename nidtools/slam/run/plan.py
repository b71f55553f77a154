"""What a ``nid slam`` call works on, checked before anything starts: the frames file and
its camera and fingerprint, the config, the output folder, the checkpoint to resume."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nidtools.artifacts.base import frames_in, resolve_reference
from nidtools.artifacts.frames import FramesReader
from nidtools.artifacts.masks import MASKS_FILENAME
from nidtools.artifacts.slam_log import LOG_FILENAME, frame_records, read_records
from nidtools.camera import PinholeCamera
from nidtools.config import Config, preset_names
from nidtools.errors import ArtifactError, NidError
from nidtools.slam.run.checkpoint import (
    RESUMABLE_VERSION,
    checkpoint_frames,
    load_checkpoint,
    reader_fingerprint,
    slam_config_differences,
)
from nidtools.slam.run.outputs import (
    CKPT_FILENAME,
    GT_FILENAME,
    INPAINTED_FILENAME,
    TRAJ_FILENAME,
    written_by_slam,
)
from nidtools.trajectory import read_tum_trajectory

log = logging.getLogger(__name__)


def frames_presets(frames_path: Path) -> tuple[str, ...]:
    """The shipped presets ``nid preprocess`` used for a frames file (e.g. ``bonn``, whose
    ``slam`` section picks the front-end for that sensor), for a run given no config of
    its own; none if the file cannot say (:func:`~nidtools.slam.run.pipeline.run_slam`
    then reports its problem)."""
    try:
        with FramesReader(frames_path) as reader:
            used = reader.config_dict.get("presets") or []
    except NidError:
        return ()
    shipped = set(preset_names())
    return tuple(p for p in used if p in shipped)


@dataclass(frozen=True)
class RunPlan:
    """What a ``nid slam`` call works on, from what it was given (:func:`plan_run`)."""

    frames_path: Path
    out_dir: Path
    presets: tuple[str, ...]
    """Config presets or files to apply (none given: those preprocess used)."""
    base_config: Config | None
    """The config a resumed checkpoint stores, under the given presets and overrides
    (None: start from the defaults)."""


def plan_run(
    frames_path: Path | None,
    out_dir: Path | None,
    resume: Path | None,
    configs: tuple[str, ...] = (),
) -> RunPlan:
    """Fill in what a ``nid slam`` call left out: without ``--resume``, the output folder
    is the folder of FRAMES and the config the presets preprocess used for it; with
    ``--resume CKPT``, FRAMES is the file the checkpoint was made from (found relative to
    the checkpoint first, so a moved run folder still resumes), the folder is the
    checkpoint's, and the config is the one it stores (unless ``configs`` are given).

    Raises:
        ArtifactError: neither FRAMES nor a checkpoint, or a checkpoint whose frames
            file is neither beside it nor where it was.
    """
    if resume is None:
        if frames_path is None:
            raise ArtifactError(
                "give FRAMES (a frames.h5 from nid preprocess), or --resume CKPT to continue a run"
            )
        frames_path = frames_in(Path(frames_path))
        presets = tuple(configs) or frames_presets(frames_path)
        return RunPlan(frames_path, Path(out_dir or frames_path.parent), presets, None)
    from nidtools.config import config_from_yaml

    resume = Path(resume)
    if not resume.is_file():
        raise ArtifactError(f"checkpoint {resume} does not exist")
    if out_dir is not None and Path(out_dir).resolve() != resume.parent.resolve():
        raise ArtifactError(
            f"a resumed run goes on in its own folder, {resume.parent}, not {out_dir} (its "
            f"log and trajectory are there): drop -o, or copy the folder to {out_dir} first "
            "and resume the copy"
        )
    if frames_path is not None and configs:  # nothing to read from it here
        return RunPlan(Path(frames_path), Path(out_dir or resume.parent), tuple(configs), None)
    payload = load_checkpoint(resume)
    if frames_path is None:
        frames_path = checkpoint_frames(payload, resume)
        if frames_path is None:
            raise ArtifactError(
                f"checkpoint {resume} was made from {payload.get('frames_path', '?')}, which is "
                f"neither beside it nor at {payload.get('frames_path_absolute', 'its old place')}: "
                f"give the frames file, `nid slam FRAMES --resume {resume}`"
            )
    base = None if configs else config_from_yaml(payload["config_yaml"])
    plan = RunPlan(Path(frames_path), Path(out_dir or resume.parent), tuple(configs), base)
    if _finished(payload, config_from_yaml(payload["config_yaml"]), plan):
        state = payload["state"]
        raise RunComplete(
            f"{resume} is of a finished run (all {int(state['next_frame'])} frames, and the "
            "passes after the last): nothing to resume; pass FRAMES --overwrite to run it again"
        )
    return plan


class RunComplete(ArtifactError):
    """``--resume`` of a run that has nothing left to do (its message says so)."""


def _finished(payload: dict, stored: Config, plan: RunPlan) -> bool:
    """Whether a checkpoint's run tracked every frame and ran what follows the last (the
    final mapping pass, the bundle adjustment), so a resume would have nothing to do."""
    state = payload["state"]
    if int(state.get("next_frame", 0)) < _frames_count(plan):
        return False
    mapped = bool(state.get("finalized")) or stored.slam.mapping.final_iters <= 0
    bundle = state.get("bundle")
    adjusted = bundle is None or bool(bundle.get("finalized"))
    return mapped and adjusted


def _frames_count(plan: RunPlan) -> int:
    try:
        with FramesReader(plan.frames_path) as reader:
            return len(reader)
    except NidError:
        return 1 << 62  # the run itself reports the frames file's problem


def resume_command(ckpt_path: Path, end: int | None = None) -> str:
    """The command that continues a run from ``ckpt_path`` (its frames file and folder
    come from the checkpoint), keeping the ``--end`` the run was given."""
    return f"nid slam --resume {ckpt_path}" + (f" --end {end}" if end is not None else "")


def slam_camera(reader: FramesReader) -> PinholeCamera:
    """The frames' camera as slam models it: a pinhole (distortion ignored, with a warning)."""
    cam = reader.camera
    if cam.is_distorted:
        log.warning(
            "the frames are not undistorted; slam uses the pinhole model and ignores distortion"
        )
        cam = cam.undistorted()
    return cam


def resumable_checkpoint(resume: Path, fingerprint: str, frames_path: Path, config: Config) -> dict:
    """The checkpoint payload, once it is checked that it may be continued here; read
    before the slam system (and its mapping process) starts, so a refusal is immediate."""
    ckpt = load_checkpoint(resume)
    if int(ckpt["format_version"]) < RESUMABLE_VERSION:
        raise ArtifactError(
            f"checkpoint {resume} was written by an older nidtools (format version "
            f"{ckpt['format_version']}), whose state this one cannot continue; run "
            "slam afresh (extract-mesh and info still read it)"
        )
    if ckpt["frames_fingerprint"] != fingerprint:
        raise ArtifactError(
            f"checkpoint {resume} belongs to another sequence than {frames_path} "
            f"(it was made from {ckpt.get('frames_path', '?')})"
        )
    diffs = slam_config_differences(ckpt["config_yaml"], config)
    if diffs:
        raise ArtifactError(
            f"checkpoint {resume} was made with another slam config "
            f"({', '.join(diffs[:5])}{'...' if len(diffs) > 5 else ''} differ); "
            f"resume with the config it stores (`nid info --show-config {resume}` "
            "shows it) or start afresh"
        )
    return ckpt


def check_run_folder(out: Path, resume: Path, ckpt: dict, seq: SlamSequence) -> None:
    """Refuse a resume into a folder whose ``log.jsonl`` or ``traj.txt`` is of another
    sequence than the checkpoint's frames (a ``ckpt.pt`` copied in from another run):
    the run would go on writing one sequence's records after another's.

    ``traj.txt``'s header names the frames file it was made from; when that file is
    there, it must be the checkpoint's (the same fingerprint). Then the records of
    ``log.jsonl`` and the rows of ``traj.txt`` must be at the frames' timestamps; only
    frames before the checkpoint's ``next_frame`` are compared (later ones are redone).

    Raises:
        ArtifactError: another frames file named, or a record or row at a time no
            frame of the checkpoint has.
    """
    timestamps_s = seq.reader.timestamps_s
    done = min(int(ckpt["state"]["next_frame"]), len(timestamps_s))
    why = (
        f"{resume} is not the checkpoint of the run in {out} (copied from another run?): "
        "put it back in its own folder, or resume a copy of that folder"
    )
    traj_path = out / TRAJ_FILENAME
    named = _frames_named_by(traj_path)
    if named is not None and not _same_frames(named, seq):
        raise ArtifactError(
            f"{traj_path} is of another sequence: it was made from {named}, the "
            f"checkpoint from {seq.path}. {why}"
        )
    log_path = out / LOG_FILENAME
    if log_path.is_file():
        for record in frame_records(read_records(log_path)):
            i, t = record.get("frame"), record.get("timestamp")
            if not isinstance(i, int) or not isinstance(t, (int, float)) or not 0 <= i < done:
                continue
            if abs(float(t) - timestamps_s[i]) > 1e-5:
                raise ArtifactError(
                    f"{log_path} is of another sequence: its frame {i} is at {t:.6f} s, the "
                    f"checkpoint's at {timestamps_s[i]:.6f} s. {why}"
                )
    if traj_path.is_file() and done:
        try:
            stamps = read_tum_trajectory(traj_path).timestamps_s
        except NidError:
            return  # a damaged trajectory is rewritten from the checkpoint
        ours = np.sort(timestamps_s[:done])
        stamps = stamps[stamps <= ours[-1] + 1e-5]  # rows after the checkpoint are redone
        at = np.searchsorted(ours, stamps)
        below, above = ours[np.maximum(at - 1, 0)], ours[np.minimum(at, len(ours) - 1)]
        nearest = np.minimum(np.abs(stamps - below), np.abs(above - stamps))
        if np.any(nearest > 1e-5):
            bad = float(stamps[int(np.argmax(nearest > 1e-5))])
            raise ArtifactError(
                f"{traj_path} is of another sequence: it has a pose at {bad:.6f} s, where "
                f"the checkpoint's frames have none. {why}"
            )


def _frames_named_by(traj_path: Path) -> Path | None:
    """The frames file a slam ``traj.txt``'s header names, where it exists."""
    try:
        with open(traj_path, encoding="utf-8") as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError):
        return None
    prefix = "# nid slam: camera-to-world poses of "
    if not first.startswith(prefix):
        return None
    return resolve_reference(traj_path.parent, first[len(prefix) :].strip())


def _same_frames(path: Path, seq: SlamSequence) -> bool:
    if path.resolve() == Path(seq.path).resolve():
        return True
    try:
        with FramesReader(path) as other:
            return reader_fingerprint(other) == seq.fingerprint
    except NidError:
        return True  # it cannot say: the timestamps below still can


RUN_FILES = (TRAJ_FILENAME, LOG_FILENAME, CKPT_FILENAME, MASKS_FILENAME, INPAINTED_FILENAME)
"""What a slam run writes into its folder (and ``groundtruth.txt``, see
:func:`~nidtools.slam.run.outputs.write_ground_truth`)."""


def clear_earlier_run(out: Path, overwrite: bool) -> None:
    """Refuse a folder that holds an earlier run, or (``overwrite``) remove that run's
    files first, so the folder never mixes two runs (a failed rerun included)."""
    earlier = [name for name in RUN_FILES if (out / name).exists()]
    if not earlier:
        return
    if not overwrite:
        go_on = (
            f", `{resume_command(out / CKPT_FILENAME)}` to continue it"
            if (out / CKPT_FILENAME).is_file()
            else " (no checkpoint was written: it cannot be continued)"
        )
        raise ArtifactError(
            f"{out} holds an earlier run ({', '.join(earlier)}): pass --overwrite to replace "
            f"it{go_on}, or another -o"
        )
    if written_by_slam(out / GT_FILENAME):
        earlier.append(GT_FILENAME)
    for name in earlier:
        try:
            (out / name).unlink()
        except OSError as exc:
            raise ArtifactError(f"cannot remove {out / name}: {exc.strerror}") from None


def check_end(end: int | None, start: int, resume: Path | None) -> None:
    if end is not None and end <= start:
        raise ArtifactError(
            f"--end {end} is not past frame {start}, where {resume} stands; give a later --end"
            if resume is not None
            else f"--end {end}: nothing to do, give at least 1"
        )


@dataclass
class SlamSequence:
    """The frames file as slam sees it: its camera, fingerprint and ground truth."""

    reader: FramesReader
    path: Path
    camera: PinholeCamera
    fingerprint: str
    anchor_frame: int | None
    """The first frame with ground truth (None: none has it)."""

    @classmethod
    def open(cls, reader: FramesReader, path: Path) -> SlamSequence:
        n = len(reader)
        if n == 0:
            raise ArtifactError(f"{path} holds no frames")
        cam = slam_camera(reader)
        fingerprint = reader_fingerprint(reader)  # (undistorting keeps the image size)
        has_gt = reader.has_gt
        return cls(reader, path, cam, fingerprint, int(np.argmax(has_gt)) if has_gt.any() else None)
