"""The root :class:`Config` and its typed conversion: plain data (YAML) to and from the
dataclasses, every value checked against its annotation."""

from __future__ import annotations

import copy
import dataclasses
import difflib
import types
import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import yaml

from nidtools.config.fields import (
    In,
    Registered,
    shown_value,
)
from nidtools.config.slam import (
    SlamConfig,
)
from nidtools.config.stages import (
    DatasetConfig,
    EvaluateConfig,
    ExportConfig,
    MeshConfig,
    PreprocessConfig,
    SynthConfig,
    VizConfig,
)
from nidtools.errors import ConfigError

CONFIG_SCHEMA_VERSION = 1


# ----------------------------------------------------------------------------- root
@dataclass
class Config:
    """The whole resolved configuration; each stage reads its own section."""

    schema_version: int = CONFIG_SCHEMA_VERSION
    presets: list[str] = field(default_factory=list)
    """The presets and files this config was built from, in order (informational)."""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    export: ExportConfig = field(default_factory=ExportConfig)
    viz: VizConfig = field(default_factory=VizConfig)


# ------------------------------------------------------------------ typed conversion
def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        ranges = [str(m) for m in meta if isinstance(m, In)]
        return _type_name(base) + (f" in {ranges[0]}" if ranges else "")
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (ints to floats...)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        value = _convert(value, base, where)
        for m in meta:
            if isinstance(m, In | Registered):
                m.check(value, where)
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        if errors and all("out of range" in e for e in errors):
            raise ConfigError(errors[0])
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {shown_value(value)}")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(
                f"{where}: {shown_value(value)} is not one of {', '.join(repr(c) for c in choices)}"
            )
        return value
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {shown_value(value)}")
        return [_convert(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {shown_value(value)}")
        return from_dict(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {shown_value(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {shown_value(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {shown_value(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {shown_value(value)}")
        return value
    raise TypeError(f"unsupported config annotation {tp!r} at {where}")  # a bug, not input


def _open_field(cls: type) -> str | None:
    """The field an open section (:attr:`MapConfig.open_section`) keeps its other keys in."""
    if not getattr(cls, "open_section", False):
        return None
    return next((f.name for f in dataclasses.fields(cls) if f.metadata.get("open")), None)


def from_dict(cls: type, data: dict, where: str = "") -> Any:
    """Build dataclass ``cls`` from nested plain data, refusing unknown keys (an open
    section keeps them for its kind to check, see :class:`MapConfig`)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    open_key = _open_field(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("open")}
    kwargs: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{where}.{key}" if where else str(key)
        if key not in fields:
            if open_key is not None:
                rest[str(key)] = copy.deepcopy(value)
                continue
            close = difflib.get_close_matches(str(key), fields, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(
                f"unknown config key {path!r}{hint}; known here: {', '.join(sorted(fields))}"
            )
        kwargs[key] = _convert(value, hints[key], path)
    if open_key is not None:
        kwargs[open_key] = rest
    missing = [
        n
        for n, f in fields.items()
        if n not in kwargs
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where or 'config'}: missing required key(s) {', '.join(missing)}")
    return cls(**kwargs)


def to_dict(config: Any) -> dict:
    """Plain nested data of a config dataclass (lists, dicts, scalars); an open section's
    other keys sit in the section itself, as in YAML."""
    return _plain(config)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            if f.metadata.get("open"):
                extra = getattr(value, f.name)
            else:
                out[f.name] = _plain(getattr(value, f.name))
        out.update(copy.deepcopy(extra))
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return copy.deepcopy(value)


def config_to_yaml(config: Config) -> str:
    return yaml.safe_dump(to_dict(config), sort_keys=False)


def config_from_yaml(text: str) -> Config:
    """Parse a stored resolved config (the inverse of :func:`config_to_yaml`)."""
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError):
        raise ConfigError("the stored config is not valid YAML") from None
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"the stored config is a {type(data).__name__}, not a mapping")
    version = data.get("schema_version", CONFIG_SCHEMA_VERSION)
    if not isinstance(version, int):
        raise ConfigError(f"the stored config's schema_version {version!r} is not a number")
    if version > CONFIG_SCHEMA_VERSION:
        raise ConfigError(
            f"config schema version {version} is newer than this nidtools supports "
            f"({CONFIG_SCHEMA_VERSION}); upgrade nidtools"
        )
    return from_dict(Config, data)
