"""The code base stays ruff and mypy clean (rules in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = shutil.which("ruff") or shutil.which("ruff", path=str(Path(sys.executable).parent))
    if ruff is None:
        pytest.skip("ruff is not installed (it comes with the [test] extra)")
    res = subprocess.run([ruff, "check", "--no-cache", str(REPO)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


def test_mypy_clean(request, tmp_path):
    """nidtools/ type-checks under [tool.mypy]; about 25 s cold, a few warm (the cache
    lives in pytest's cache folder, or this test's tmp folder without one)."""
    mypy = shutil.which("mypy", path=str(Path(sys.executable).parent)) or shutil.which("mypy")
    if mypy is None:
        pytest.skip("mypy is not installed (it comes with the [test] extra)")
    cache = getattr(request.config, "cache", None)  # None under -p no:cacheprovider
    cache_dir = cache.mkdir("mypy") if cache is not None else tmp_path / "mypy_cache"
    res = subprocess.run(
        [
            mypy,
            "--config-file", str(REPO / "pyproject.toml"),
            "--cache-dir", str(cache_dir),
            # The packages of the Python running the tests, wherever mypy is installed.
            "--python-executable", sys.executable,
            str(REPO / "nidtools"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr


def test_every_package_ships():
    """Each sub-package of nidtools and cli (as nidtools.cli) is listed in pyproject.toml
    (an explicit list, because configs/ and cli/ are mapped in), so `pip install .`
    installs it."""
    import tomllib

    listed = set(
        tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    # cli/ installs as nidtools.cli (package-dir), as configs/ does as nidtools.presets.
    found = {
        ".".join(("nidtools", *p.parent.relative_to(REPO).parts) if top == "cli" else
                 p.parent.relative_to(REPO).parts)
        for top in ("nidtools", "cli")
        for p in (REPO / top).rglob("__init__.py")
    }  # fmt: skip
    assert found - listed == set(), f"add to [tool.setuptools] packages: {sorted(found - listed)}"
    assert "cli" not in listed  # no top-level `cli` package to clash with other distributions'
    package_dir = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert package_dir["package-dir"]["nidtools.cli"] == "cli"
