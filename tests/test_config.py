"""The configuration: one source for the training defaults, a described schema, a generated reference."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hexpipe.config import (
    DEFAULT_CONFIG,
    SCHEMA,
    ConfigError,
    hyperparameters_from_config,
    load_config,
    reference_markdown,
)
from hexpipe.rl.hyperparameters import (
    DDPG_KEYS,
    REFERENCE48,
    REWARD_KEYS,
    TOP_KEYS,
    Hyperparameters,
)

ROOT = Path(__file__).resolve().parent.parent


def _properties(schema: dict, prefix: str = ""):
    for key, prop in schema.get("properties", {}).items():
        yield f"{prefix}{key}", prop
        yield from _properties(prop, f"{prefix}{key}.")
    extra = schema.get("additionalProperties")
    if isinstance(extra, dict) and "properties" in extra:
        yield from _properties(extra, f"{prefix}NAME.")


def test_every_schema_key_is_described():
    schema = yaml.safe_load(SCHEMA.read_text())
    undocumented = [k for k, p in _properties(schema) if len(p.get("description", "")) < 10]
    assert not undocumented, undocumented


def test_the_schema_and_the_dataclass_name_the_same_training_keys():
    schema = yaml.safe_load(SCHEMA.read_text())["properties"]
    fields = {f.name for f in dataclasses.fields(Hyperparameters)}
    assert set(schema["ddpg"]["properties"]) == set(DDPG_KEYS) <= fields
    assert set(schema["reward"]["properties"]) == set(REWARD_KEYS) and set(REWARD_KEYS.values()) <= fields
    assert set(TOP_KEYS) <= set(schema) and set(TOP_KEYS) <= fields
    assert set(REFERENCE48) <= set(DDPG_KEYS)


def test_the_shipped_config_names_no_training_default_and_gets_the_dataclass_values():
    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    assert not set(raw) & {"ddpg", "reward", *TOP_KEYS}, "the defaults live in hexpipe/rl/hyperparameters.py"
    cfg = load_config()
    hp = hyperparameters_from_config(cfg, observations="C", replicant=0, preset_name="demo")
    default = Hyperparameters()
    for key in (*DDPG_KEYS, *REWARD_KEYS.values(), *TOP_KEYS):
        assert getattr(hp, key) == getattr(default, key), key
    # the adopted values, not [48]'s plain ones, are the defaults (decisions.md, levers)
    assert all(getattr(default, k) != v for k, v in REFERENCE48.items())


def test_a_key_the_user_gives_wins_and_the_rest_is_filled(tmp_path):
    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    raw["ddpg"] = {"tau": 0.001, "hidden": [32, 16]}
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(raw))
    cfg = load_config(p)
    assert cfg["ddpg"]["tau"] == 0.001 and cfg["ddpg"]["hidden"] == [32, 16]
    assert cfg["ddpg"]["reward_scale"] == Hyperparameters().reward_scale
    hp = hyperparameters_from_config(cfg, observations="", replicant=0, preset_name="smoke")
    assert hp.fingerprint()["hidden"] == [32, 16] and hp.fingerprint()["tau"] == 0.001
    raw["ddpg"] = {"hidden": [32]}
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="ddpg.hidden"):
        load_config(p)


def test_docs_config_md_is_current():
    """docs/config.md is generated (`hexpipe config --markdown`); regenerate it when the schema or a
    default changes."""
    assert (ROOT / "docs/config.md").read_text() == reference_markdown(), (
        "run: hexpipe config --markdown > docs/config.md"
    )
    out = subprocess.run(
        [sys.executable, "-m", "hexpipe", "config", "--markdown"], capture_output=True, text=True, check=True
    ).stdout
    assert out == reference_markdown()
    assert "| `ddpg.tau` | number > 0 ≤ 1 | 0.005 |" in out


def test_config_write_and_config_json_give_the_workflow_the_same_config(tmp_path, capsys):
    """Issue 29: `hexpipe config --write` writes the effective config (defaults filled, keys sorted)
    atomically, as the workflow's effective_config job does from --config-json; the cell stages get that
    JSON text, and reading it back gives the config the file holds."""
    from hexpipe.cli import main
    from hexpipe.config import config_json, config_yaml, load_config_json

    cfg = load_config()
    cfg["preset"] = "smoke"
    out = tmp_path / "results" / "smoke" / "config.yaml"
    assert main(["config", "--config-json", config_json(cfg), "--write", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    assert out.read_text() == config_yaml(cfg) and yaml.safe_load(out.read_text()) == cfg
    assert load_config_json(config_json(cfg)) == cfg == load_config(out)
    assert [p.name for p in out.parent.iterdir()] == ["config.yaml"]  # no temporary file left beside it
    assert main(["config", "--config", str(out), "--write", str(out)]) == 0  # a file's own config: unchanged
    assert out.read_text() == config_yaml(cfg)
    with pytest.raises(ConfigError, match="--config-json: presets.smoke: 3 is not of type 'object'"):
        load_config_json(config_json({**cfg, "presets": {**cfg["presets"], "smoke": 3}}))
