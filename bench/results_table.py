"""The results table of a ``bench_baselines`` result file, as Markdown (the README's).

    python bench/results_table.py                      # the newest bench/results/baselines-*.json
    python bench/results_table.py bench/results/baselines-20261225T0830Z.json

One row per sequence: nid's and Open3D's ATE (cm, RMSE after SE(3) alignment) and their
ratio, the ratio of their seconds per frame in the same run, then the run's date and
commit. The figures are the file's; nothing is measured here.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def newest(folder: Path = RESULTS) -> Path | None:
    """The newest baselines result file in ``folder`` (by its name's UTC time) of a run
    over every sequence (one with ``--only`` is a partial recheck, no results table)."""
    for path in sorted(folder.glob("baselines-*.json"), reverse=True):
        if not json.loads(path.read_text()).get("only"):
            return path
    return None


def table(record: dict) -> str:
    """The Markdown table of one result record (``bench_baselines.write_result``)."""
    date = record.get("started_utc", "?")[:10]
    commit = record.get("commit", "?") + ("+" if record.get("dirty") else "")
    lines = [
        "| sequence | frames | nid ATE cm | Open3D ATE cm | ATE ratio | time ratio | date "
        "| commit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in record["rows"]:
        n, o = r["nid"], r["open3d"]
        o_ate = f"{o['ate_cm']:.2f}" if o else "-"
        ratio = f"{n['ate_cm'] / o['ate_cm']:.2f}" if o else "-"
        time_ratio = f"{n['s_per_frame'] / o['s_per_frame']:.2f}" if o else "-"
        lines.append(
            f"| {r['name']} | {n['frames']} | {n['ate_cm']:.2f} | {o_ate} | {ratio} | "
            f"{time_ratio} | {date} | {commit} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("result", nargs="?", type=Path, help="a baselines result file")
    args = ap.parse_args()
    path = args.result or newest()
    if path is None:
        sys.exit(f"no baselines result in {RESULTS}: run bench/bench_baselines.py first")
    print(table(json.loads(path.read_text())))


if __name__ == "__main__":
    main()
