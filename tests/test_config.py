import pytest
import yaml

from nidtools.config import (
    Config,
    config_from_yaml,
    config_to_yaml,
    preset_names,
    resolve_config,
)
from nidtools.errors import ConfigError
from nidtools.preprocess.segmenter import segmenter_settings


def test_defaults_resolve():
    cfg = resolve_config()
    assert isinstance(cfg, Config)
    assert cfg.dataset.association_tolerance_s == 0.02
    assert cfg.preprocess.refine.radius_px == 5
    assert "person" in segmenter_settings(cfg.preprocess, "yolo").dynamic_classes


def test_presets_ship_and_load():
    assert {"tum", "bonn", "replica"} <= set(preset_names())
    assert resolve_config(["replica"]).preprocess.segmenter == "none"
    assert resolve_config(["bonn"]).dataset.camera == "bonn"
    assert resolve_config(["bonn"]).slam.tracking.frontend == "hybrid"
    assert resolve_config(["tum"]).slam.tracking.frontend == "dense"
    assert resolve_config(["tum"]).dataset.depth_scale == 5000.0


def test_layers_in_order(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("preprocess:\n  refine:\n    radius_px: 3\n  depth_revision:\n    tau1_m: 0.2\n")
    cfg = resolve_config(
        ["tum", str(f)],
        flags={"dataset.stride": 2, "dataset.start": None},
        overrides=[
            "preprocess.refine.radius_px=7",
            "preprocess.yolo.dynamic_classes=[person, dog]",
        ],
    )
    assert cfg.preprocess.refine.radius_px == 7  # --set beats the file
    assert cfg.preprocess.depth_revision.tau1_m == 0.2  # the file beats the preset
    assert cfg.preprocess.depth_revision.max_depth_m == 6.0  # the preset beats the defaults
    assert cfg.dataset.stride == 2 and cfg.dataset.start == 0  # None flags are skipped
    assert segmenter_settings(cfg.preprocess, "yolo").dynamic_classes == ["person", "dog"]
    assert cfg.presets == ["tum", str(f)]


def test_int_accepted_for_float_and_null_for_optional():
    cfg = resolve_config(overrides=["preprocess.depth_revision.tau1_m=1", "dataset.end=null"])
    assert cfg.preprocess.depth_revision.tau1_m == 1.0
    assert isinstance(cfg.preprocess.depth_revision.tau1_m, float)
    assert cfg.dataset.end is None


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "preprocess.refine.radius=3",
            "unknown config key 'preprocess.refine.radius'.*did you mean 'radius_px'",
        ),
        ("preprocess.refine.radius_px=abc", "preprocess.refine.radius_px: expected an integer"),
        ("dataset.undistort=3", "expected true or false"),
        ("nonsense", "not of the form section.key=value"),
    ],
)
def test_bad_overrides_are_clear(override, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config(overrides=[override])


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_config([str(tmp_path / "missing.yaml")])
    bad = tmp_path / "bad.yaml"
    bad.write_text("dataset: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        resolve_config([str(bad)])
    with pytest.raises(ConfigError, match="neither a config file nor a preset"):
        resolve_config(["nosuchpreset"])


def test_yaml_round_trip_is_exact():
    cfg = resolve_config(
        ["tum"],
        overrides=[
            "dataset.intrinsics={fx: 500, fy: 501, cx: 320, cy: 240, width: 640, height: 480}"
        ],
    )
    assert cfg.dataset.intrinsics.fx == 500.0
    text = config_to_yaml(cfg)
    assert config_from_yaml(text) == cfg
    assert yaml.safe_load(text)["schema_version"] == 1


def test_newer_schema_refused():
    with pytest.raises(ConfigError, match="newer"):
        config_from_yaml("schema_version: 99\n")


# ------------------------------------------------------------- ranges, YAML hardening
@pytest.mark.parametrize(
    "override, key, interval",
    [
        ("slam.keyframes.tau2=5", "slam.keyframes.tau2", "(0, 2]"),
        ("slam.keyframes.tau2=0", "slam.keyframes.tau2", "(0, 2]"),
        ("slam.mapping.n_rays=0", "slam.mapping.n_rays", "[1, inf)"),
        ("slam.mapping.iters=-5", "slam.mapping.iters", "[0, inf)"),
        ("slam.checkpoint_every=0", "slam.checkpoint_every", "[1, inf)"),
        ("slam.render.n_surf=-1", "slam.render.n_surf", "[0, inf)"),
        ("slam.seed=-1", "slam.seed", "[0, inf)"),
        ("mesh.voxel_m=0", "mesh.voxel_m", "(0, inf)"),
        ("mesh.voxel_m=-0.1", "mesh.voxel_m", "(0, inf)"),
        ("mesh.level=1", "mesh.level", "(0, 1)"),
        ("slam.map.max_memory_mb=0", "slam.map.max_memory_mb", "(0, inf)"),
        ("dataset.end=0", "dataset.end", "[1, inf)"),
        ("slam.tracking.lost.min_overlap=1.5", "slam.tracking.lost.min_overlap", "[0, 1]"),
        ("slam.tracking.features.min_inliers=3", "slam.tracking.features.min_inliers", "[6, inf)"),
        ("preprocess.compression=10", "preprocess.compression", "[0, 9]"),
        ("slam.motion.sigmas=.nan", "slam.motion.sigmas", "(0, inf)"),
    ],
)
def test_every_value_is_range_checked_where_it_is_declared(override, key, interval):
    with pytest.raises(ConfigError) as err:
        resolve_config(overrides=[override])
    assert str(err.value).startswith(f"{key} = ")
    assert str(err.value).endswith(f"is out of range: it must be in {interval}")


def test_values_in_range_and_optional_nulls_pass():
    cfg = resolve_config(
        overrides=["slam.keyframes.tau2=2", "slam.mapping.iters=0", "slam.map.max_memory_mb=null"]
    )
    assert cfg.slam.keyframes.tau2 == 2.0 and cfg.slam.mapping.iters == 0
    assert cfg.slam.map.max_memory_mb is None


def test_a_huge_value_is_cut_in_the_message():
    with pytest.raises(ConfigError) as err:
        resolve_config(overrides=["mesh.voxel_m=" + "x" * 5000])
    assert len(str(err.value)) < 300


def test_yaml_aliases_and_duplicate_keys_are_refused(tmp_path):
    # The "billion laughs": each level repeats the one before nine times.
    levels = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, 9):
        levels.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(levels) + "\nslam:\n  map:\n    voxel_m: *a8\n")
    with pytest.raises(ConfigError, match=r"uses a YAML alias \(\*a0\).*\(line 2\)") as err:
        resolve_config([str(bomb)])
    assert len(str(err.value)) < 300
    dup = tmp_path / "dup.yaml"
    dup.write_text("slam:\n  seed: 1\n  threads: 1\n  seed: 2\n")
    with pytest.raises(ConfigError, match=r"gives the key 'seed' twice \(line 4\)"):
        resolve_config([str(dup)])
    with pytest.raises(ConfigError, match="alias"):
        resolve_config(overrides=["slam.seed=*x"])
