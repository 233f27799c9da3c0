"""Load and validate the study configuration (``config/design.yaml``).

The JSON schema in ``workflow/schemas/design.schema.yaml`` is the single definition of what a valid
configuration is; Snakemake validates against the same file, so a typo fails at start with the key named.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = ROOT / "config" / "design.yaml"
SCHEMA = ROOT / "workflow" / "schemas" / "design.schema.yaml"


class ConfigError(ValueError):
    """The configuration file is missing, malformed, or fails the schema."""


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Read, merge ``overrides`` (top-level keys) and validate a configuration; return a plain dict."""
    path = Path(path) if path else DEFAULT_CONFIG
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        cfg = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc
    cfg = copy.deepcopy(cfg or {})
    cfg.update(overrides or {})
    validate_config(cfg, source=str(path))
    return cfg


def validate_config(cfg: dict[str, Any], source: str = "config") -> None:
    import jsonschema

    schema = yaml.safe_load(SCHEMA.read_text())
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = ".".join(str(p) for p in e.absolute_path) or "(top level)"
        raise ConfigError(f"{source}: {where}: {e.message}")
    if cfg["preset"] not in cfg["presets"]:
        raise ConfigError(f"{source}: preset {cfg['preset']!r} is not one of {sorted(cfg['presets'])}")


def preset(cfg: dict[str, Any], name: str | None = None) -> dict[str, Any]:
    """The budget of preset ``name`` (default: the configured one); unknown names are a ConfigError."""
    name = name or cfg["preset"]
    if name not in cfg["presets"]:
        raise ConfigError(f"unknown preset {name!r}; known presets: {', '.join(sorted(cfg['presets']))}")
    return dict(cfg["presets"][name], name=name)
