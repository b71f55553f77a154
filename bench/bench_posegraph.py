"""Time the pose graph's solve (``posegraph.optimize``) against the keyframe count.

    python bench/bench_posegraph.py                      # 40, 100 and 200 keyframes
    python bench/bench_posegraph.py --keyframes 40 400
    python bench/bench_posegraph.py --baseline 78ffa51   # and the old code, in this run

Each graph is a wandering chain of keyframes (steps of about 3 cm and 1 degree) with
its odometry edges and, from the fifth keyframe on, two loop edges to random keyframes
among the 30 before it, every measurement off by about 1 mm and 0.06 degree; the solve
starts from the true poses moved by about 3 mm and 0.2 degree, keyframe 0 fixed, as
``KeyframeGraph.connect`` calls it after each loop edge. A long recording reaches a
few hundred keyframes, and each keyframe with a confirmed loop edge solves the whole
graph once, inside tracking. One thread, best of ``--repeat``; the cost after the
solve is printed so that two revisions can be seen to reach the same optimum. With
``--baseline REV`` the old code solves the same graphs first, then this checkout's, in
fresh processes one after the other, and the ratios follow.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._common import add_baseline_option, checkout, child_json


def _graph(n: int, seed: int = 0):
    """(start poses, edges) of an ``n``-keyframe chain with loop edges."""
    import numpy as np

    from nidtools.geometry import invert_pose, se3_exp
    from nidtools.slam.graph.posegraph import Edge

    rng = np.random.default_rng(seed)
    true = [np.eye(4)]
    for _ in range(n - 1):
        true.append(true[-1] @ se3_exp(np.r_[rng.normal(0, 0.03, 3), rng.normal(0, 0.02, 3)]))
    information = np.diag([1e4] * 3 + [1e5] * 3)
    edges = []
    for i in range(n - 1):
        loops = rng.integers(max(0, i - 30), i + 1, size=2) if i > 3 else []
        for j in [i + 1, *(int(j) for j in loops)]:
            if j != i:
                T_i_j = invert_pose(true[i]) @ true[j] @ se3_exp(rng.normal(0, 1e-3, 6))
                edges.append(Edge(i, j, T_i_j, information))
    start = {k: T @ se3_exp(rng.normal(0, 3e-3, 6)) for k, T in enumerate(true)}
    start[0] = true[0]
    return start, edges


def child(keyframes: list[int], repeat: int) -> None:
    """Solve each graph with this process's nidtools; print JSON."""
    from nidtools.slam.graph.posegraph import edge_cost, optimize
    from nidtools.threads import limit_threads

    limit_threads(1)
    rows = []
    for n in keyframes:
        start, edges = _graph(n)
        optimize(start, edges, {0})  # first call: imports and caches
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = optimize(start, edges, {0})
            best = min(best, time.perf_counter() - t0)
        rows.append({"keyframes": n, "edges": len(edges), "ms": 1000 * best,
                     "cost": edge_cost(edges, out)})  # fmt: skip
    print(json.dumps(rows))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--keyframes", type=int, nargs="+", default=[40, 100, 200])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    add_baseline_option(ap)
    args = ap.parse_args()
    if args.child:
        child(args.keyframes, args.repeat)
        return
    old = checkout(args.baseline) if args.baseline else None
    cmd = [
        __file__,
        "--child",
        "--repeat",
        str(args.repeat),
        "--keyframes",
        *map(str, args.keyframes),
    ]
    before = child_json(cmd, old) if old is not None else None
    now = child_json(cmd)
    print(f"pose graph solve, one thread, best of {args.repeat}:")
    for k, row in enumerate(now):
        line = (
            f"  {row['keyframes']:4d} keyframes, {row['edges']:4d} edges: {row['ms']:7.1f} ms "
            f"(cost {row['cost']:.6g})"
        )
        if before is not None:
            b = before[k]
            ratio = row["ms"] / b["ms"]
            line += f"; old {b['ms']:7.1f} ms (cost {b['cost']:.6g}), new / old {ratio:.2f}x"
        print(line)


if __name__ == "__main__":
    main()
