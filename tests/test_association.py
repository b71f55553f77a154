import numpy as np

from nidtools.association import associate_greedy


def test_one_to_one_nearest_within_tolerance():
    a = np.array([0.0, 0.033, 0.066, 0.1])
    b = np.array([0.001, 0.035, 0.2])
    ia, ib = associate_greedy(a, b, 0.02)
    assert ia.tolist() == [0, 1]
    assert ib.tolist() == [0, 1]


def test_each_stamp_used_once_best_pair_wins():
    # Both a's are within tolerance of b[0]; the closer one gets it.
    a = np.array([0.0, 0.012])
    b = np.array([0.010])
    ia, ib = associate_greedy(a, b, 0.02)
    assert ia.tolist() == [1] and ib.tolist() == [0]


def test_tolerance_is_strict_like_associate_py():
    ia, _ = associate_greedy(np.array([0.0]), np.array([0.02]), 0.02)
    assert len(ia) == 0


def test_matches_brute_force_greedy():
    rng = np.random.default_rng(3)
    a = np.sort(rng.uniform(0, 10, 300))
    b = np.sort(rng.uniform(0, 10, 280))
    ia, ib = associate_greedy(a, b, 0.02)
    pairs = sorted(
        (abs(x - y), i, j) for i, x in enumerate(a) for j, y in enumerate(b) if abs(x - y) < 0.02
    )
    used_a, used_b, ref = set(), set(), []
    for _, i, j in pairs:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            ref.append((i, j))
    assert sorted(ref) == list(zip(ia.tolist(), ib.tolist(), strict=True))
