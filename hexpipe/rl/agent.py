"""The thesis's DDPG networks (SPEC §5) and loading a trained actor without the trainer.

Actor:  obs -> 400 -> ReLU -> 300 -> ReLU -> act -> tanh          (actions in [-1, 1])
Critic: obs -> 400 -> ReLU -> 300 ─┐
        act --------------> 300 ───┴─ add -> ReLU -> 1            (MATLAB's [48] layout)

Initialisation ("true fan-in", Lillicrap et al. 2016 §7): every hidden layer's weights and biases are
U(-1/sqrt(fan_in), +1/sqrt(fan_in)) with fan_in = the layer's *input* width (some reference
implementations mistakenly use the output width); the output layers are U(-3e-3, 3e-3) so the initial
policy is near the zero action (= the nominal gait) and the initial Q is near zero.

``agent.pt`` (written by :func:`save_actor`) holds the actor's weights plus everything needed to rebuild
it: observation set, sizes, hidden widths and the environment's observation-normalisation version.
:func:`load_actor` needs only torch and this module.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from hexpipe import atomic  # atomic.save_torch looked up at the call (tests simulate a full disk)
from hexpipe.rl.checkpoint import load_error_text

HIDDEN = (400, 300)
FINAL_INIT = 3e-3
AGENT_FORMAT = 1  # version of the agent.pt layout


def fan_in_init_(layer: nn.Linear, bound: float | None = None) -> nn.Linear:
    """Uniform init in ±bound, bound = 1/sqrt(in_features) unless given."""
    b = 1.0 / math.sqrt(layer.in_features) if bound is None else bound
    with torch.no_grad():
        layer.weight.uniform_(-b, b)
        layer.bias.uniform_(-b, b)
    return layer


class Actor(nn.Module):
    """obs -> 400 -> 300 -> act, ReLU, tanh output. ``preact`` gives the pre-tanh output."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, int] = HIDDEN):
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = int(obs_dim), int(act_dim), tuple(hidden)
        self.fc1 = fan_in_init_(nn.Linear(obs_dim, hidden[0]))
        self.fc2 = fan_in_init_(nn.Linear(hidden[0], hidden[1]))
        self.out = fan_in_init_(nn.Linear(hidden[1], act_dim), FINAL_INIT)

    def preact(self, obs: torch.Tensor) -> torch.Tensor:
        # the layers' own F.linear calls, without three nn.Module calls: the trainer acts through this
        # once per control step, where each call costs ~10 µs after an update has flushed the caches
        fc1, fc2, out = self.fc1, self.fc2, self.out
        h = torch.relu(F.linear(obs, fc1.weight, fc1.bias))
        return F.linear(torch.relu(F.linear(h, fc2.weight, fc2.bias)), out.weight, out.bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.preact(obs))


class Critic(nn.Module):
    """Q(obs, act): observation branch 400-300 plus action branch 300, added, ReLU, -> 1.

    ``obs_features`` and ``head`` split the forward pass so a trainer can evaluate the observation branch
    once and reuse it for the critic and the actor loss (the branch does not depend on the action).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, int] = HIDDEN):
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = int(obs_dim), int(act_dim), tuple(hidden)
        self.fc1 = fan_in_init_(nn.Linear(obs_dim, hidden[0]))
        self.fc2 = fan_in_init_(nn.Linear(hidden[0], hidden[1]))
        self.act_fc = fan_in_init_(nn.Linear(act_dim, hidden[1]))
        self.out = fan_in_init_(nn.Linear(hidden[1], 1), FINAL_INIT)

    def obs_features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.fc2(torch.relu(self.fc1(obs)))

    def head(self, features: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.out(torch.relu(features + self.act_fc(act)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.head(self.obs_features(obs), act)


def save_actor(actor: Actor, path: str | Path, **meta: Any) -> None:
    """Write ``agent.pt`` atomically: weights + sizes + ``meta`` (observations, normalisation version...)."""
    payload = {
        "format": AGENT_FORMAT,
        "obs_dim": actor.obs_dim,
        "act_dim": actor.act_dim,
        "hidden": list(actor.hidden),
        "state_dict": {k: v.detach().clone() for k, v in actor.state_dict().items()},
        **meta,
    }
    atomic.save_torch(payload, path)


def load_actor(path: str | Path) -> tuple[Actor, dict[str, Any]]:
    """Rebuild a trained actor from ``agent.pt``; returns ``(actor in eval mode, metadata)``.

    The metadata has ``observations`` (the observation-set letters, "" for none), ``obs_dim``,
    ``act_dim``, ``hidden``, ``normalisation`` and whatever else the trainer recorded.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no agent file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - truncated zip, corrupt pickle, unsafe global, I/O error
        raise ValueError(f"{path}: unreadable agent file ({load_error_text(exc)}); retrain the cell") from None
    if not isinstance(payload, dict) or payload.get("format") != AGENT_FORMAT:
        raise ValueError(f"{path}: not a hexpipe agent file (format {AGENT_FORMAT})")
    try:
        actor = Actor(payload["obs_dim"], payload["act_dim"], tuple(payload["hidden"]))
        actor.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError) as exc:  # a missing field, or weights of other shapes
        raise ValueError(f"{path}: damaged agent file ({type(exc).__name__}: {load_error_text(exc)})") from None
    actor.eval()
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    return actor, meta


def flush_denormals() -> None:
    """Flush subnormal floats to zero (FTZ/DAZ) in this thread, for torch, numpy and MuJoCo alike:
    subnormal arithmetic takes the CPU's slow path (issue 15). Every process that trains or evaluates
    calls this, so training and evaluation compute alike."""
    torch.set_flush_denormal(True)


@torch.no_grad()
def act(actor: Actor, obs) -> "torch.Tensor":
    """Deterministic action in [-1, 1] for one observation (array-like) — the evaluation policy."""
    x = torch.as_tensor(obs, dtype=torch.float32)
    return actor(x.unsqueeze(0) if x.ndim == 1 else x).squeeze(0)
