"""A synthetic dynamic indoor scene with exact ground truth (``nid synth``).

Public datasets lack what the tests need: TUM has no ground-truth masks or meshes,
Replica no moving objects. This renders both, deterministically for a seed.
"""

from nidtools.synth.sequence import SynthSummary, run_synth, synth_camera

__all__ = ["SynthSummary", "run_synth", "synth_camera"]
