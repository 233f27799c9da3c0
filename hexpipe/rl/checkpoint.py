"""A cell's training state on disk: two generations of ``state.pt`` plus append-only replay-buffer chunks."""

from __future__ import annotations

import errno
import os
import shutil
import sys
from pathlib import Path

from hexpipe import atomic  # atomic.save_torch looked up at the call (tests simulate a full disk)
from hexpipe.results import checkpoint_dir, end_state_dir  # noqa: F401  (re-exported; hexpipe.results owns the layout)

CHECKPOINT_FORMAT = 2  # 2: no exploration module state (OUNoise restarts each episode)


# --------------------------------------------------------------------------------------------------
# checkpoints


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be read (moved aside), or a checkpoint that cannot be written."""


class UnsafeCheckpointError(ValueError):
    """A checkpoint file holding types outside :func:`safe_globals`: not loaded, and left where it is."""


def safe_globals() -> list:
    """The only classes and functions a checkpoint file may name beyond torch.load's weights_only
    defaults (tensors, containers of Python scalars and strings): a replay-buffer chunk is a TensorDict,
    pickled by tensordict as ``_make_td(TensorDict, state)``. ``state.pt`` needs none: it holds tensors,
    optimiser state dicts, the numpy bit-generator state (a dict of Python ints) and rows of Python
    floats."""
    from tensordict._reductions import _make_td
    from tensordict._td import TensorDict

    return [_make_td, TensorDict]


def load_error_text(exc: BaseException) -> str:
    """A torch.load error in one line: its cause (the weights_only wrapper states it last, after advice to
    load unsafely that does not apply here), else its first line."""
    text = str(exc)
    marker = "WeightsUnpickler error:"
    if marker in text:
        text = text.split(marker, 1)[1].split("Check the documentation of torch.load", 1)[0]
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return (lines[0] if lines else "") or type(exc).__name__


def _unsafe_globals(path: Path, allowed: list) -> list[str]:
    """The globals ``path`` names beyond the weights_only defaults and ``allowed``; [] for an unreadable
    file (a truncated zip, a corrupt pickle) or one that names none."""
    import torch

    try:
        with torch.serialization.safe_globals(allowed):
            return list(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # noqa: BLE001 - unreadable: the caller moves it aside
        return []


class Checkpointer:
    """Training state in ``DIR.ckpt``: ``state.pt`` plus replay-buffer chunks ``buffer-<start>-<end>.pt``.

    Chunks hold transitions [start, end) in the order they were added, written once; ``state.pt``
    (written last, atomically) says how many transitions are valid, so a crash between the two writes
    is harmless. The previous generation is kept as ``state-prev.pt``: a state file that cannot be read
    (truncated by a full disk or a broken copy) is moved aside as ``<name>.bad`` and the previous one is
    used; an unreadable chunk likewise. Chunks wholly overwritten in the ring buffer (for both
    generations) are pruned.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.committed = 0  # transitions covered by the state.pt on disk

    @property
    def state_file(self) -> Path:
        return self.path / "state.pt"

    @property
    def previous_file(self) -> Path:
        return self.path / "state-prev.pt"

    def exists(self) -> bool:
        return self.state_file.is_file() or self.previous_file.is_file()

    def generations(self) -> list[Path]:
        """State files on disk, newest first."""
        return [p for p in (self.state_file, self.previous_file) if p.is_file()]

    def chunks(self) -> list[tuple[int, int, Path]]:
        out = []
        for p in self.path.glob("buffer-*-*.pt"):
            try:
                a, b = (int(x) for x in p.stem.split("-")[1:3])
            except ValueError:
                continue
            out.append((a, b, p))
        return sorted(out)

    def save(self, state: dict, rb, stored: int, capacity: int) -> None:
        """Write the transitions added since the last committed state, then ``state.pt`` (the one before
        becomes ``state-prev.pt``). A failed write raises :class:`CheckpointError` and keeps the last good
        generation."""
        try:
            self._save(state, rb, stored, capacity)
        except (OSError, RuntimeError) as exc:
            free = shutil.disk_usage(self.path).free if self.path.is_dir() else None
            if getattr(exc, "errno", None) == errno.ENOSPC or (free is not None and free < 64 * 2**20):
                reason = (
                    f"no space left on device ({free / 2**20:.0f} MiB free)"
                    if free is not None
                    else "no space left on device"
                )
            else:
                reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            raise CheckpointError(
                f"checkpoint write failed in {self.path}: {reason}; the last good checkpoint "
                f"({len(self.generations())} generation(s)) is kept"
            ) from exc

    def _save(self, state: dict, rb, stored: int, capacity: int) -> None:
        import torch

        self.path.mkdir(parents=True, exist_ok=True)
        for _a, b, p in self.chunks():  # leftovers of a crash between a chunk and its state.pt
            if b > self.committed:
                p.unlink(missing_ok=True)
        if stored > self.committed:
            start = max(self.committed, stored - capacity)
            idx = torch.arange(start, stored) % capacity
            atomic.save_torch(rb.storage.get(idx).clone(), self.path / f"buffer-{start:012d}-{stored:012d}.pt")
        previous = self.committed
        if self.state_file.is_file():
            os.replace(self.state_file, self.previous_file)
        atomic.save_torch(dict(state, stored=stored), self.state_file)
        self.committed = stored
        for _a, b, p in self.chunks():  # prune chunks the ring buffer has overwritten for both generations
            if b <= min(stored, previous) - capacity:
                p.unlink(missing_ok=True)

    def _load_file(self, path: Path):
        import torch

        allowed = safe_globals()
        try:
            with torch.serialization.safe_globals(allowed):
                return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unreadable file: truncated zip, bad pickle, I/O error
            unsafe = _unsafe_globals(path, allowed)
            if unsafe:  # readable, but not safely: left in place, never moved aside or trained over
                raise UnsafeCheckpointError(
                    f"{path}: holds types outside the checkpoint allowlist ({', '.join(unsafe)}), so it was "
                    f"not loaded (it could run code): written by an older hexpipe or elsewhere? Remove "
                    f"{self.path} to train the cell afresh"
                ) from None
            self.quarantine(path)
            raise CheckpointError(
                f"{path} is unreadable ({load_error_text(exc)}); moved aside as {path.name}.bad"
            ) from exc

    def quarantine(self, path: Path) -> None:
        if path.exists():
            os.replace(path, path.with_name(path.name + ".bad"))

    def readable_states(self):
        """(state file, state) of each generation that loads, newest first; an unreadable one is moved aside
        with a warning on stderr and skipped (what resuming and continuing an end state both do)."""
        for generation in self.generations():
            try:
                yield generation, self.load(generation)
            except CheckpointError as exc:
                print(f"warning: {exc}", file=sys.stderr, flush=True)

    def load(self, path: Path | None = None) -> dict:
        """Read a state file (default: the newest); an unreadable one is moved aside (CheckpointError)."""
        state = self._load_file(path or self.generations()[0])
        self.committed = int(state["stored"])
        return state

    def restore_buffer(self, rb, stored: int, capacity: int) -> None:
        """Refill ``rb`` so that transition i sits at ring index i % capacity, as uninterrupted."""
        first = max(0, stored - capacity)
        pos = None
        for a, b, p in self.chunks():
            if b <= first or a >= stored:
                continue
            data = self._load_file(p)
            lo, hi = max(a, first), min(b, stored)
            if pos is None:
                if lo != first:
                    raise CheckpointError(f"checkpoint {self.path}: replay chunks do not cover [{first}, {stored})")
                rb._writer._cursor = first % capacity
            elif lo != pos:
                raise CheckpointError(f"checkpoint {self.path}: replay chunks have a gap at {pos}")
            rb.extend(data[lo - a : hi - a])
            pos = hi
        if (pos or 0) != stored and stored > 0:
            raise CheckpointError(f"checkpoint {self.path}: replay chunks end at {pos}, state says {stored}")
        if hasattr(rb._writer, "_write_count"):
            rb._writer._write_count = stored

    def drop_previous(self, capacity: int) -> None:
        """Remove the previous generation and the chunks only it needed (an end state keeps one, issue 25)."""
        self.previous_file.unlink(missing_ok=True)
        for _a, b, p in self.chunks():
            if b <= self.committed - capacity:
                p.unlink(missing_ok=True)

    def remove(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
