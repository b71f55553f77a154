"""One registry mechanism for the four kinds of plug-in (``nidtools.registry``): a package
outside nidtools adds a front-end, a map kind, a dataset layout and a segmenter through
entry points, as pip installs them, and every process knows them (the mapping process
reads the same metadata) without an edit to nidtools."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nidtools.config import resolve_config
from nidtools.errors import ConfigError
from nidtools.registry import FRONTENDS, LAYOUTS, MAP_KINDS, REGISTRIES, SEGMENTERS

REPO = Path(__file__).resolve().parents[1]

PLUGIN = '''
from nidtools.datasets.base import DatasetLayout
from nidtools.preprocess.segmenter import NONE
from nidtools.slam.tracking.frontends.dense import DenseFrontend


class StillFrontend(DenseFrontend):
    """A third front-end: the dense one under another name."""

    name = "still"


LAYOUT = DatasetLayout(
    name="never", matches=lambda root: False, open=None, expected="nothing (a test's)"
)
SEGMENTER = NONE
'''

ENTRY_POINTS = """\
[nidtools.frontends]
still = nid_plugin_demo:StillFrontend

[nidtools.map_kinds]
grids2 = nidtools.slam.mapping.maps.grids:GridMap

[nidtools.layouts]
never = nid_plugin_demo:LAYOUT

[nidtools.segmenters]
nothing = nid_plugin_demo:SEGMENTER
"""


@pytest.fixture
def plugin(tmp_path) -> Path:
    """An installed plug-in package as pip leaves it: its module and its dist-info."""
    root = tmp_path / "site"
    root.mkdir()
    (root / "nid_plugin_demo.py").write_text(PLUGIN)
    dist = root / "nid_plugin_demo-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: nid-plugin-demo\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(ENTRY_POINTS)
    return root


def test_a_plugin_package_adds_one_of_each_kind_through_entry_points(plugin, monkeypatch):
    """Broken by a registry that reads no entry points: none of the four is known."""
    monkeypatch.syspath_prepend(str(plugin))
    assert "still" in FRONTENDS and "grids2" in MAP_KINDS
    assert list(LAYOUTS)[-1] == "never" and "nothing" in SEGMENTERS  # after the built-ins
    cfg = resolve_config(overrides=["slam.tracking.frontend=still"]).slam.tracking
    from nidtools.camera import PinholeCamera
    from nidtools.slam.tracking.frontends import build_frontend

    frontend = build_frontend(PinholeCamera(64, 48, 50.0, 50.0, 31.5, 23.5), cfg)
    assert type(frontend).__name__ == "StillFrontend" and frontend.name == "still"
    assert SEGMENTERS.load("nothing") is SEGMENTERS.load("none")
    from nidtools.slam.mapping.maps import map_class
    from nidtools.slam.mapping.maps.grids import GridMap

    assert map_class("grids2") is GridMap


def test_another_process_knows_the_plugins_from_the_installed_metadata(plugin):
    """What the mapping process sees: a fresh interpreter with the plug-in on its path
    lists it in every registry without importing it."""
    code = (
        "import json, sys; from nidtools.registry import REGISTRIES; "
        "print(json.dumps({k: list(r) for k, r in REGISTRIES.items()})); "
        "print('nid_plugin_demo' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(plugin), str(REPO)])}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    names, imported = res.stdout.splitlines()
    known = json.loads(names)
    assert known["frontends"] == ["dense", "hybrid", "still"]
    assert known["map_kinds"] == ["grids", "grids2"]
    assert known["layouts"] == ["tum", "replica", "folder", "never"]
    assert known["segmenters"] == ["none", "masks", "yolo", "nothing"]
    assert imported == "False"  # named from metadata; imported only when chosen


@pytest.mark.parametrize(
    ("key", "registry"),
    [
        ("slam.tracking.frontend", "frontends"),
        ("slam.map.kind", "map_kinds"),
        ("dataset.layout", "layouts"),
        ("preprocess.segmenter", "segmenters"),
    ],
)
def test_the_config_checks_each_name_against_its_registry(key, registry):
    """One error for every kind, naming the known entries. Broken by a config field
    that accepts any string (the name fails later, deep in a stage)."""
    known = ", ".join(sorted(REGISTRIES[registry]))
    with pytest.raises(ConfigError, match=rf"^{key}: 'nope' is not a .*; known: .*{known}"):
        resolve_config(overrides=[f"{key}=nope"])


def test_a_name_registered_at_run_time_is_known_and_can_be_taken_back():
    SEGMENTERS.register("later", "nidtools.preprocess.segmenter:NONE")
    try:
        assert resolve_config(overrides=["preprocess.segmenter=later"]).preprocess.segmenter
    finally:
        del SEGMENTERS["later"]
    assert "later" not in SEGMENTERS
    with pytest.raises(ValueError, match="not module:attribute"):
        FRONTENDS.register("bad", "no_colon")
