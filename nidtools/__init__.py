"""nidtools: dense RGB-D SLAM in dynamic scenes with a neural implicit map (NID-SLAM).

The stages talk only through versioned files on disk:

    dataset folder --preprocess--> frames.h5 --slam--> ckpt.pt + traj.txt --> mesh / metrics

Conventions used everywhere are written once in :mod:`nidtools.geometry`.
"""

__version__ = "0.1.0"


def _source_checkout_cli() -> None:
    """In a source checkout (the tests, ``python -m nidtools.cli.main`` in a clone) the
    click commands are the top-level ``cli/`` folder; installed, pyproject's package-dir
    puts that same folder at ``nidtools/cli``. Make ``nidtools.cli`` mean it in both."""
    import importlib.abc
    import importlib.util
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent
    cli = here.parent / "cli"
    if (here / "cli").is_dir() or not (cli / "main.py").is_file():
        return  # installed (or no cli/ beside us): the normal import finds it

    class _Finder(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name != "nidtools.cli":
                return None  # its submodules are found through its __path__
            return importlib.util.spec_from_file_location(
                name, cli / "__init__.py", submodule_search_locations=[str(cli)]
            )

    # First, before an editable install's finder, which maps nidtools.cli to the cli/ of
    # the checkout it was installed from (another one, when this is a bench's worktree).
    sys.meta_path.insert(0, _Finder())


_source_checkout_cli()
