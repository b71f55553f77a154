"""Helpers the tests import: builders of known inputs and shared assertions, no tests.

Plain functions and constants only; fixtures stay in the conftest.py files. Nothing
outside tests/ (bench/, examples/, nidtools/) imports from here.

- ``cli``: run ``nid`` in-process and check its one-line errors.
- ``evo_reference``: the trajectory metrics through evo's Python API, the reference.
- ``meshes``: meshes with known geometry (trimesh) and a small camera.
- ``onnx_graphs``: tiny ONNX graphs with known outputs.
- ``slam_frames``: ``FAST`` slam overrides and ``make_frames``, small synthetic frames files.
- ``synthetic_trajectories``: estimates made from ground truth (noise, drift, Sim(3)).
- ``tiny_sequence``: a tiny TUM-layout RGB-D sequence with exact ground truth.
- ``workflow``: ``nid_command``, the ``nid`` executable the workflow jobs run.
"""
