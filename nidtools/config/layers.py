"""How a config is resolved: presets, files and ``key=value`` overrides in layers, and
what the CLI's ``--help`` says of a key."""

from __future__ import annotations

import dataclasses
import functools
import typing
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from nidtools.config.fields import shown_value
from nidtools.config.schema import (
    CONFIG_SCHEMA_VERSION,
    Config,
    from_dict,
    to_dict,
)
from nidtools.errors import ConfigError


# --------------------------------------------------------------------------- layers
def _presets_dir():
    """The shipped presets: package data ``nidtools.presets`` when installed, else the
    source checkout's ``configs/`` (running from a clone without installing)."""
    try:
        return resources.files("nidtools.presets")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "configs"


def preset_names() -> list[str]:
    """Names of the presets shipped in ``configs/``."""
    return sorted(
        p.name[: -len(".yaml")] for p in _presets_dir().iterdir() if p.name.endswith(".yaml")
    )


class _StrictYamlError(yaml.YAMLError):
    def __init__(self, message: str, line: int):
        super().__init__(message)
        self.message, self.line = message, line


MAX_NESTING = 64
"""Deepest nesting of lists and mappings a config may have (the schema needs 4): PyYAML
composes nested nodes by recursion, and a 200k-deep list ended in a RecursionError."""


class _StrictLoader(yaml.SafeLoader):
    """YAML for configs: no aliases (``*name`` repeats a node, and nested repeats grow
    without bound: a "billion laughs" file), no key given twice in a mapping (YAML
    keeps the last, silently), and at most :data:`MAX_NESTING` levels."""

    _depth = 0

    def compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _StrictYamlError(
                f"uses a YAML alias (*{event.anchor}); configs take plain values",
                event.start_mark.line + 1,
            )
        if self._depth >= MAX_NESTING:
            mark = self.peek_event().start_mark
            raise _StrictYamlError(f"nests more than {MAX_NESTING} levels deep", mark.line + 1)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):  # type: ignore[no-untyped-def]
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise _StrictYamlError(
                    f"gives the key {shown_value(key)} twice", key_node.start_mark.line + 1
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def _load_yaml(text: str) -> Any:
    try:
        return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader: no arbitrary objects
    except ValueError as exc:  # int() of a number past Python's 4300-digit limit
        if "digits" not in str(exc):
            raise
        raise _StrictYamlError("holds an integer of more than 4300 digits", 1) from None


def _read_layer(spec: str) -> dict:
    """YAML mapping of a preset name or a file path."""
    path = Path(spec)
    preset = _presets_dir() / f"{spec}.yaml"
    # A file wins over a preset of its name; a folder never does (a folder called `tum`
    # beside the dataset must not hide the tum preset).
    if path.is_file():
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read config file {spec}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(
                f"config file {spec} is not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                f"offset {exc.start}); save it as UTF-8"
            ) from None
    elif path.suffix in (".yaml", ".yml"):
        raise ConfigError(f"config file {spec} does not exist")
    elif preset.is_file() and path.name == spec:
        text = preset.read_text()
    else:
        raise ConfigError(
            f"{spec!r} is neither a config file nor a preset (presets: {', '.join(preset_names())})"
        )
    try:
        data = _load_yaml(text)
    except _StrictYamlError as exc:
        raise ConfigError(f"config {spec} {exc.message} (line {exc.line})") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        at = f" at line {line + 1}" if line is not None else ""
        raise ConfigError(f"config {spec} is not valid YAML{at}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config {spec} must be a mapping of sections, got {type(data).__name__}")
    data.pop("schema_version", None)
    data.pop("presets", None)
    return data


def parse_override(item: str) -> tuple[list[str], Any]:
    """``'a.b.c=value'`` -> (['a', 'b', 'c'], parsed value)."""
    if "=" not in item:
        raise ConfigError(f"override {item!r} is not of the form section.key=value")
    key, raw = item.split("=", 1)
    keys = [k for k in key.strip().split(".") if k]
    if not keys:
        raise ConfigError(f"override {item!r} has an empty key")
    try:
        value = _load_yaml(raw) if raw.strip() else ""
    except _StrictYamlError as exc:
        raise ConfigError(f"override {shown_value(item)} {exc.message}") from None
    except yaml.YAMLError:
        value = raw
    return keys, value


def _merge(base: dict, layer: dict) -> dict:
    out = dict(base)
    for key, value in layer.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _set_path(data: dict, keys: list[str], value: Any) -> dict:
    layer: dict = {}
    node = layer
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return _merge(data, layer)


def resolve_config(
    config_specs: list[str] | tuple[str, ...] = (),
    flags: dict[str, Any] | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    base: Config | None = None,
) -> Config:
    """Resolve defaults <- presets/files <- command flags <- ``--set`` overrides.

    Args:
        base: start from this config instead of the defaults (e.g. the one a
            checkpoint stores, when resuming).
        config_specs: preset names or YAML paths, applied in order.
        flags: ``{"section.key": value}`` from the command's own options; ``None``
            values (option not given) are skipped.
        overrides: ``"section.key=value"`` strings.

    Raises:
        ConfigError: a file is missing or malformed, a key is unknown, a value has
            the wrong type.
    """
    data = to_dict(base if base is not None else Config())
    for spec in config_specs:
        data = _merge(data, _read_layer(spec))
    for key, value in (flags or {}).items():
        if value is not None:
            data = _set_path(data, key.split("."), value)
    for item in overrides:
        keys, value = parse_override(item)
        data = _set_path(data, keys, value)
    data["presets"] = (list(base.presets) if base is not None else []) + list(config_specs)
    data["schema_version"] = CONFIG_SCHEMA_VERSION
    return from_dict(Config, data)


# ------------------------------------------------------------- for the CLI's --help
def field_info(key: str) -> tuple[Any, Any]:
    """(type hint, dataclass default) of a dotted config key, e.g. ``"mesh.voxel_m"``:
    the one source the CLI takes its choices and shown defaults from."""
    cls: Any = Config
    parts = key.split(".")
    for i, name in enumerate(parts):
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            raise KeyError(f"no config key {'.'.join(parts[: i + 1])}")
        f, tp = fields[name], hints[name]
        if i < len(parts) - 1:
            cls = tp
            continue
        if f.default is not dataclasses.MISSING:
            return tp, f.default
        assert f.default_factory is not dataclasses.MISSING  # every config field has a default
        return tp, f.default_factory()
    raise KeyError(key)


@functools.cache
def _preset_layers() -> dict[str, dict]:
    """Every shipped preset's YAML mapping, read once per process."""
    return {name: _read_layer(name) for name in preset_names()}


def preset_values(key: str) -> dict[str, Any]:
    """{preset name: value} of the shipped presets that set ``key``."""
    out = {}
    for name, layer in _preset_layers().items():
        data: Any = layer
        for part in key.split("."):
            data = data.get(part) if isinstance(data, dict) else None
        if data is not None:
            out[name] = data
    return out
