"""Central pattern generator: six coupled Hopf oscillators (thesis eqs. 4–6) and the mapping functions
(eqs. 9–11) that turn oscillator states into 18 joint commands.

Oscillator i (legs in :data:`hexpipe.sim.robot.LEG_NAMES` order, leg 1 = LF is the leader)::

    ẋᵢ = α(μ − rᵢ²)xᵢ − ω yᵢ
    ẏᵢ = β(μ − rᵢ²)yᵢ + ω xᵢ + δ Σⱼ Δⱼᵢ,      Δⱼᵢ = yⱼ cos θⱼⁱ − xⱼ sin θⱼⁱ

Leader–follower coupling (thesis §3.6): each follower couples only to the leader, ``θ = lag[i]``; the
leader is uncoupled. With the leader at phase φ, ``Δ = sin(φ − θ)`` pulls the follower's ``y`` towards a
phase ``θ`` *behind* the leader, so ``lag`` is a phase lag in radians.

Gaits (:data:`GAITS`): *tripod* lags (0, π, 0, π, 0, π) — {LF, LR, RM} against {LM, RR, RF}, a true
tripod with three feet down at all times (the thesis prints −π/2 for the followers, which does not give
a tripod; see docs/decisions.md); *wave*: successive legs lag by π/3.

Because the coupling acts on ``y`` only (exactly as eq. 5), a follower does not settle at exactly
``lag``: it settles a constant extra angle behind (≈ 12° at the defaults) and at a slightly larger
amplitude. The extra angle is the same for every follower and every lag (the equations are invariant
to a time shift of the leader), so the *differences* between followers are exactly the configured ones.

Integration: fixed-step RK4 at the physics rate. The oscillators do not depend on the robot, so an env
integrates a whole episode's table once (:meth:`HopfCPG.table`) and re-uses it.

Mapping (eqs. 9–11), per leg: hip θ₁ = s·k₀·y (s = −1 on the left, +1 on the right, so that the leg
swings forward while the knee is up), knee θ₂ = k₁·x + b₁, ankle θ₃ = k₂·θ₂ + b₂. The 30 actions in
[−1, 1] map linearly onto k₀, k₁, k₂ ∈ [0, 0.3] and b₁, b₂ ∈ [−0.1, 0.1] (thesis Table 4), per leg in the
order k₀ k₁ k₂ b₁ b₂; the zero action gives mid-range parameters, the *nominal gait*.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

TRIPOD = (0.0, math.pi, 0.0, math.pi, 0.0, math.pi)
WAVE = tuple(i * math.pi / 3 for i in range(6))
GAITS: dict[str, tuple[float, ...]] = {"tripod": TRIPOD, "wave": WAVE}

#: Hip sign per leg: left legs (LF, LM, LR) −1, right legs (RR, RM, RF) +1.
HIP_SIGN = np.array([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0])

#: Action → mapping-parameter ranges, per leg (thesis Table 4; k minimum 0 adopted).
PARAM_NAMES = ("k0", "k1", "k2", "b1", "b2")
PARAM_LOW = np.array([0.0, 0.0, 0.0, -0.1, -0.1])
PARAM_HIGH = np.array([0.3, 0.3, 0.3, 0.1, 0.1])
_MID, _HALF_SPAN = (PARAM_HIGH + PARAM_LOW) / 2, (PARAM_HIGH - PARAM_LOW) / 2
# the same per action, leg after leg (flat arrays: cheaper for numpy than a (6, 5) broadcast)
_MID_30, _HALF_SPAN_30, _LOW_30, _HIGH_30 = (np.tile(v, 6) for v in (_MID, _HALF_SPAN, PARAM_LOW, PARAM_HIGH))


@dataclasses.dataclass(frozen=True)
class HopfParams:
    """Hopf oscillator parameters (SPEC §3)."""

    mu: float = 1.0
    """Squared limit-cycle amplitude (amplitude √μ)."""
    alpha: float = 10.0
    """Convergence rate of x (1/s)."""
    beta: float = 10.0
    """Convergence rate of y (1/s)."""
    delta: float = 10.0
    """Coupling strength (1/s); δ = 2 gives the slow, blended transition of thesis Fig. 17."""
    frequency: float = 2.0
    """Oscillation frequency f (Hz); ω = 2πf."""

    @property
    def omega(self) -> float:
        return 2 * math.pi * self.frequency


def gait_lags(gait: str | tuple[float, ...]) -> np.ndarray:
    """Phase lags (rad) behind the leader for each leg; the leader's entry is ignored."""
    if isinstance(gait, str):
        if gait not in GAITS:
            raise ValueError(f"unknown gait {gait!r}; known gaits: {', '.join(GAITS)}")
        gait = GAITS[gait]
    lags = np.asarray(gait, dtype=float)
    if lags.shape != (6,):
        raise ValueError(f"a gait needs 6 phase lags, got {lags.shape}")
    return lags


class HopfCPG:
    """Six leader–follower coupled Hopf oscillators, integrated with fixed-step RK4.

    ``schedule`` is a list of ``(t_start_s, gait)``; the gait can change at run time and the state stays
    continuous (only the coupling targets change).
    """

    def __init__(self, params: HopfParams = HopfParams(), gait: str | tuple = "tripod"):
        self.p = params
        self.lags = gait_lags(gait)

    def derivative(self, x: np.ndarray, y: np.ndarray, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        g = p.mu - (x * x + y * y)
        dx = p.alpha * g * x - p.omega * y
        dy = p.beta * g * y + p.omega * x
        coupling = y[0] * np.cos(lags) - x[0] * np.sin(lags)
        coupling[0] = 0.0  # the leader is not coupled
        return dx, dy + p.delta * coupling

    def step(self, x: np.ndarray, y: np.ndarray, dt: float, lags: np.ndarray | None = None):
        """One RK4 step of length ``dt`` (s); returns the new (x, y)."""
        lags = self.lags if lags is None else lags
        k1x, k1y = self.derivative(x, y, lags)
        k2x, k2y = self.derivative(x + 0.5 * dt * k1x, y + 0.5 * dt * k1y, lags)
        k3x, k3y = self.derivative(x + 0.5 * dt * k2x, y + 0.5 * dt * k2y, lags)
        k4x, k4y = self.derivative(x + dt * k3x, y + dt * k3y, lags)
        return (
            x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x),
            y + dt / 6 * (k1y + 2 * k2y + 2 * k3y + k4y),
        )

    def table(
        self,
        n_steps: int,
        dt: float,
        x0: np.ndarray | None = None,
        y0: np.ndarray | None = None,
        schedule: list[tuple[float, str | tuple]] | None = None,
    ) -> np.ndarray:
        """States at t = 0, dt, …, n_steps·dt: array (n_steps + 1, 2, 6) of (x, y)."""
        x = np.full(6, math.sqrt(self.p.mu)) if x0 is None else np.array(x0, float)
        y = np.zeros(6) if y0 is None else np.array(y0, float)
        events = sorted((float(t), gait_lags(g)) for t, g in (schedule or []))
        lags = self.lags
        out = np.empty((n_steps + 1, 2, 6))
        out[0] = x, y
        for k in range(n_steps):
            t = k * dt
            while events and events[0][0] <= t + 1e-12:
                lags = events.pop(0)[1]
            x, y = self.step(x, y, dt, lags)
            out[k + 1] = x, y
        return out

    def steady_state(self, dt: float, settle_s: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
        """State on the locked limit cycle after ``settle_s`` seconds from a symmetric start."""
        n = int(round(settle_s / dt))
        # Start each follower near its target phase so locking is quick and unambiguous.
        x0 = np.cos(-self.lags)
        y0 = np.sin(-self.lags)
        x0[0], y0[0] = 1.0, 0.0
        final = self.table(n, dt, x0, y0)[-1]
        return final[0].copy(), final[1].copy()


def actions_to_params(action: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """30 actions in [−1, 1] → (6, 5) mapping parameters k₀ k₁ k₂ b₁ b₂ per leg (clipped to range),
    written into ``out`` (a contiguous float array of 30) when given."""
    a = np.asarray(action, dtype=float).reshape(30)
    p = np.multiply(a, _HALF_SPAN_30, out=out)
    p += _MID_30
    np.maximum(p, _LOW_30, out=p)
    return np.minimum(p, _HIGH_30, out=p).reshape(6, 5)


def params_to_actions(params: np.ndarray) -> np.ndarray:
    """Inverse of :func:`actions_to_params`: (6, 5) parameters → 30 actions."""
    p = np.asarray(params, dtype=float).reshape(6, 5)
    return (2.0 * (p - PARAM_LOW) / (PARAM_HIGH - PARAM_LOW) - 1.0).reshape(30)


def joint_commands(x: np.ndarray, y: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Mapping functions (eqs. 9–11): oscillator states (..., 6) and parameters (6, 5) → commands (..., 18).

    Commands are nominal-space joint angles (rad) in hip, knee, ankle order per leg. Leading axes of
    ``x`` and ``y`` (e.g. a block of physics steps) are broadcast.
    """
    k0, k1, k2, b1, b2 = (params[:, i] for i in range(5))
    hip = HIP_SIGN * k0 * y
    knee = k1 * x + b1
    ankle = k2 * knee + b2
    return np.stack([hip, knee, ankle], axis=-1).reshape(*np.shape(x)[:-1], 18)


def phase(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Oscillator phase (rad) from its state: x = r cos φ, y = r sin φ."""
    return np.arctan2(y, x)
