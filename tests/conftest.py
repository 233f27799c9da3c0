"""Shared fixtures: the synthetic results tree (tests/synthetic.py), built and drawn once per session."""

from __future__ import annotations

from pathlib import Path

import pytest
from synthetic import build_results

from hexpipe.cli import main


@pytest.fixture(scope="session")
def results(tmp_path_factory) -> Path:
    """A synthetic ``results/smoke`` directory with its figures drawn (figures.json and the images)."""
    root = build_results(tmp_path_factory.mktemp("results") / "smoke")
    assert main(["figures", "--results", str(root)]) == 0
    return root
