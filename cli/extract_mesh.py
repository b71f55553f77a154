"""``nid extract-mesh CKPT -o mesh.ply``."""

from __future__ import annotations

from pathlib import Path

import click

from nidtools.config import resolve_config

from .common import (
    InputPath,
    common_options,
    config_option,
    out_option,
    report,
    threads_option,
    with_logging,
)


@click.command("extract-mesh")
@click.argument("ckpt", type=InputPath())
@out_option("out_path", "Mesh file; .ply, .obj or .glb.", "mesh.ply beside CKPT")
@config_option("--voxel", key="mesh.voxel_m", type=float, help="Marching-cubes voxel size, metres.")
@config_option("--cull", key="mesh.cull", help="Remove geometry no camera saw.")
@threads_option("mesh.threads")
@common_options("mesh.voxel_m=0.01")
@with_logging
def extract_mesh(
    ckpt: Path, out_path: Path, voxel, cull, threads, configs, overrides, quiet
) -> None:
    """Marching cubes on the map in CKPT, coloured by the colour decoder, culled to what
    the cameras saw, in the same frame as traj.txt."""
    # Imported here, not at the top, so that `nid --help` stays fast.
    from nidtools.mesh import extract_mesh as run

    config = resolve_config(
        configs, {"mesh.voxel_m": voxel, "mesh.cull": cull, "mesh.threads": threads}, overrides
    )
    summary = run(ckpt, out_path or ckpt.parent / "mesh.ply", config.mesh, progress=not quiet)
    report(summary.lines(), quiet)
