"""Typed configuration: dataclasses per stage, YAML presets, ``key=value`` overrides.

A resolved :class:`Config` is built in layers, later ones winning:

1. the dataclass defaults below,
2. the YAML presets or files given with ``--config`` (a preset is named by its
   file stem in ``configs/``: ``tum``, ``bonn``, ``replica``), in order; when none
   is given, the stage may pick the preset that fits the dataset layout,
3. the command's own flags (``--model``, ``--start``, ...),
4. ``--set section.key=value`` overrides, values parsed as YAML scalars or lists.

Every artifact stores ``config_to_yaml(config)``, the fully resolved result, so any
output says how it was made. Configs are stored as plain data with a schema
version, never pickled.
"""

from __future__ import annotations

from nidtools.config.fields import (
    MAX_SHOWN_CHARS,
    AtLeastOne,
    Count,
    In,
    NonNegative,
    Positive,
    Registered,
    Share,
)
from nidtools.config.layers import (
    field_info,
    parse_override,
    preset_names,
    preset_values,
    resolve_config,
)
from nidtools.config.schema import (
    CONFIG_SCHEMA_VERSION,
    Config,
    config_from_yaml,
    config_to_yaml,
    from_dict,
    to_dict,
)
from nidtools.config.slam import (
    BundleConfig,
    FeatureConfig,
    GraphConfig,
    InpaintConfig,
    KeyframeConfig,
    LostConfig,
    MapConfig,
    MappingConfig,
    MotionConfig,
    RenderConfig,
    SlamConfig,
    TrackingConfig,
)
from nidtools.config.stages import (
    DatasetConfig,
    DepthRevisionConfig,
    EvaluateConfig,
    ExportConfig,
    IntrinsicsConfig,
    MeshConfig,
    PreprocessConfig,
    RefineConfig,
    SynthConfig,
    VizConfig,
)

__all__ = [
    "CONFIG_SCHEMA_VERSION",
    "MAX_SHOWN_CHARS",
    "AtLeastOne",
    "BundleConfig",
    "Config",
    "Count",
    "DatasetConfig",
    "DepthRevisionConfig",
    "EvaluateConfig",
    "ExportConfig",
    "FeatureConfig",
    "GraphConfig",
    "In",
    "InpaintConfig",
    "IntrinsicsConfig",
    "KeyframeConfig",
    "LostConfig",
    "MapConfig",
    "MappingConfig",
    "MeshConfig",
    "MotionConfig",
    "NonNegative",
    "Positive",
    "PreprocessConfig",
    "RefineConfig",
    "Registered",
    "RenderConfig",
    "Share",
    "SlamConfig",
    "SynthConfig",
    "TrackingConfig",
    "VizConfig",
    "config_from_yaml",
    "config_to_yaml",
    "field_info",
    "from_dict",
    "parse_override",
    "preset_names",
    "preset_values",
    "resolve_config",
    "to_dict",
]
