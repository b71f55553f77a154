"""Is a refactor a refactor? ``nid slam`` and ``nid extract-mesh`` with an older revision
and with this checkout, one after the other, on the same frames: are ``traj.txt`` and
``mesh.ply`` the same bytes, and what became of ``ckpt.pt``'s size and extract-mesh's time.

    python bench/bench_same_outputs.py A/frames.h5 B/frames.h5 --baseline HEAD~3
    python bench/bench_same_outputs.py A/frames.h5 --baseline 2981b7a --resume-at 90

Each run uses the presets its frames file was preprocessed with (as ``nid slam`` does).
``--resume-at N`` also stops each version's run of the first file at frame N and resumes
it, and compares that trajectory with the uninterrupted one's. Exit 1 if any output
differs (``--no-check`` only prints).
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import add_baseline_option, add_check_option, checkout, nid


def _run(code: Path | None, frames: Path, out: Path) -> tuple[float, float]:
    """slam then extract-mesh into ``out``; their seconds."""
    t0 = time.perf_counter()
    nid("slam", frames, "-o", out, "--quiet", "--overwrite", code=code)
    t1 = time.perf_counter()
    nid("extract-mesh", out / "ckpt.pt", "-o", out / "mesh.ply", "--quiet", code=code)
    return t1 - t0, time.perf_counter() - t1


def _resumed(code: Path | None, frames: Path, out: Path, at: int) -> Path:
    nid("slam", frames, "-o", out, "--quiet", "--overwrite", "--end", at, code=code)
    nid("slam", "--resume", out / "ckpt.pt", "--quiet", code=code)
    return out / "traj.txt"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("frames", nargs="+", type=Path, help="frames.h5 files")
    ap.add_argument("--resume-at", type=int, help="also stop the first file's runs here and resume")
    add_baseline_option(ap)
    add_check_option(ap)
    args = ap.parse_args()
    if not args.baseline:
        ap.error("give --baseline REV: the revision to compare with")
    old = checkout(args.baseline)
    differ: list[str] = []
    with tempfile.TemporaryDirectory(prefix="nid-same-") as tmp:
        root = Path(tmp)
        print("sequence        traj    mesh    ckpt MB old -> new   extract-mesh s old -> new")
        for k, frames in enumerate(args.frames):
            outs = {}
            secs = {}
            for name, code in (("old", old), ("new", None)):
                outs[name] = root / name / f"{k}"
                secs[name] = _run(code, frames, outs[name])
            same = {
                f: filecmp.cmp(outs["old"] / f, outs["new"] / f, shallow=False)
                for f in ("traj.txt", "mesh.ply")
            }
            differ += [f"{frames}: {f}" for f, ok in same.items() if not ok]
            mb = [(outs[n] / "ckpt.pt").stat().st_size / 1e6 for n in ("old", "new")]
            print(
                f"{frames.parent.parent.name[:14]:14s}  "
                + "  ".join(f"{'same' if same[f] else 'DIFFER':6s}" for f in same)
                + f"  {mb[0]:7.1f} -> {mb[1]:6.1f} ({mb[1] / mb[0]:.2f}x)"
                + f"   {secs['old'][1]:6.1f} -> {secs['new'][1]:6.1f}",
                flush=True,
            )
        if args.resume_at is not None:
            frames = args.frames[0]
            for name, code in (("old", old), ("new", None)):
                traj = _resumed(code, frames, root / name / "resumed", args.resume_at)
                whole = root / name / "0" / "traj.txt"
                equal = filecmp.cmp(traj, whole, shallow=False)
                print(f"{name}: stopped at {args.resume_at} and resumed "
                      f"{'==' if equal else '!='} uninterrupted")  # fmt: skip
            if not filecmp.cmp(
                root / "old" / "resumed" / "traj.txt",
                root / "new" / "resumed" / "traj.txt",
                shallow=False,
            ):
                differ.append(f"{frames}: resumed traj.txt")
            else:
                print("resumed traj.txt: same (old, new)")
    print(f"outputs that differ: {', '.join(differ) if differ else 'none'}")
    if differ and args.check:
        sys.exit(1)


if __name__ == "__main__":
    main()
