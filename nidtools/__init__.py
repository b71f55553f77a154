"""nidtools: dense RGB-D SLAM in dynamic scenes with a neural implicit map (NID-SLAM).

The stages talk only through versioned files on disk:

    dataset folder --preprocess--> frames.h5 --slam--> ckpt.pt + traj.txt --> mesh / metrics

Conventions used everywhere are written once in :mod:`nidtools.geometry`.
"""

__version__ = "0.1.0"
