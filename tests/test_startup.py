"""A stage process's start-up (hexpipe.startup): the garbage collector paused while heavy modules import."""

from __future__ import annotations

import gc
import importlib
import subprocess
import sys

import pytest

from hexpipe.cli import main
from hexpipe.startup import collector_paused, import_dependencies


@pytest.fixture(autouse=True)
def _unfrozen():
    gc.unfreeze()
    yield
    gc.enable()
    gc.unfreeze()


def test_every_stage_dependency_imports():
    """A typo in a stage's DEPENDENCIES would fail every job of that stage."""
    for module in ("hexpipe.rl.train", "hexpipe.rl.evaluate", "hexpipe.rl.follow"):
        deps = importlib.import_module(module).DEPENDENCIES
        assert "torch" in deps
        import_dependencies(deps)
    assert "torchrl.objectives" in importlib.import_module("hexpipe.rl.train").DEPENDENCIES


def test_the_collector_is_paused_in_the_block_and_survivors_are_frozen():
    with collector_paused():
        assert not gc.isenabled()
        kept = [object() for _ in range(10)]
    assert gc.isenabled() and gc.get_freeze_count() > 0 and kept
    gc.unfreeze()
    with pytest.raises(RuntimeError), collector_paused():
        raise RuntimeError("boom")
    assert gc.isenabled() and gc.get_freeze_count() == 0  # an error: collector back on, nothing frozen
    with pytest.raises(SystemExit):
        main(["train", "--no-such-option"])
    assert gc.isenabled()


def test_a_bad_training_invocation_fails_before_importing_torchrl(tmp_path):
    """The heavy imports come after the arguments are checked: a bad invocation fails in about a second."""
    argv = ["train", "--observations", "AX", "--replicant", "0", "--preset", "smoke", "--out", str(tmp_path)]
    code = f"import sys; from hexpipe.cli import main; rc = main({argv!r}); print(rc, 'torchrl' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["2", "False"], r.stdout + r.stderr
