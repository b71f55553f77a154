"""The evaluation stage: trajectory (ATE, RPE) and reconstruction metrics, as the
reference tools compute them.

* :mod:`~nidtools.evaluate.matching` pairs estimated and ground-truth poses (evo's
  nearest-timestamp rule, or by index);
* :mod:`~nidtools.evaluate.alignment` fits the Umeyama SE(3)/Sim(3) alignment;
* :mod:`~nidtools.evaluate.trajectory_metrics` computes ATE and RPE (evo's definitions);
* :mod:`~nidtools.evaluate.reconstruction` the NICE-SLAM mesh metrics, culling, Depth L1;
* :mod:`~nidtools.evaluate.render` rasterises depth for Depth L1;
* :mod:`~nidtools.evaluate.report` and :mod:`~nidtools.evaluate.plot` the outputs;
* :func:`run_evaluate` ties them together for ``nid evaluate``.
"""

from nidtools.evaluate.alignment import Alignment, estimate_alignment, umeyama
from nidtools.evaluate.pipeline import run_evaluate
from nidtools.evaluate.reconstruction import ReconstructionResult, evaluate_reconstruction
from nidtools.evaluate.report import EvaluationReport
from nidtools.evaluate.trajectory_metrics import (
    ErrorStats,
    RpeResult,
    TrajectoryResult,
    evaluate_trajectory,
)

__all__ = [
    "Alignment",
    "ErrorStats",
    "EvaluationReport",
    "ReconstructionResult",
    "RpeResult",
    "TrajectoryResult",
    "estimate_alignment",
    "evaluate_reconstruction",
    "evaluate_trajectory",
    "run_evaluate",
    "umeyama",
]
