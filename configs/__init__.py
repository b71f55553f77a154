"""YAML presets, shipped inside the package as ``nidtools.presets`` (see pyproject.toml)."""
