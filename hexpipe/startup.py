"""A stage process's start-up: long-lived imported objects kept out of the garbage collector's scans.

Importing torch, TorchRL and MuJoCo makes ~390 000 objects that live as long as the process. Python's
cyclic garbage collector, triggered again and again while the heap grew, scanned them all: six full
collections, ~1.5 s, during a training job's imports; paused, one collection takes ~0.5 s. End to end
(docs/benchmarks.md) an evaluation job went from 4.85 to 4.29 s and a smoke training job from 9.69 to
9.42 s (medians of six; the latter within the run-to-run noise).
:func:`collector_paused` pauses it while a stage imports its module (``hexpipe.cli``) and
:func:`import_dependencies` while it imports its heavy dependencies, once its arguments are checked
(a bad invocation still fails in a second); each then collects once and freezes the survivors
(``gc.freeze``), which are never scanned again. Everything made later is collected as usual, and no
result depends on when the collector runs.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
from collections.abc import Iterable, Iterator


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """The block runs with the cyclic collector off (then back as it was); on a normal exit the
    survivors are frozen."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
    gc.collect()
    gc.freeze()


def import_dependencies(modules: Iterable[str]) -> None:
    """Import ``modules`` (a stage's ``DEPENDENCIES``) inside :func:`collector_paused`."""
    with collector_paused():
        for name in modules:
            importlib.import_module(name)
