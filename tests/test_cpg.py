"""Hopf CPG (thesis eqs. 2-11): limit cycle, phase locking, gait switching, mapping functions."""

import math

import numpy as np
import pytest

from hexpipe.sim import cpg

DT = 0.0025


def _lags(table: np.ndarray) -> np.ndarray:
    """Circular-mean phase lag (rad) of each oscillator behind oscillator 1 over a table."""
    ph = np.arctan2(table[:, 1], table[:, 0])
    return np.angle(np.exp(1j * (ph[:, :1] - ph)).mean(axis=0))


@pytest.mark.parametrize("mu,freq", [(1.0, 2.0), (4.0, 1.0), (0.25, 3.0)])
def test_single_oscillator_limit_cycle_amplitude_and_period(mu, freq):
    c = cpg.HopfCPG(cpg.HopfParams(mu=mu, frequency=freq, delta=0.0))
    tab = c.table(int(8 / DT), DT, x0=np.full(6, 0.1), y0=np.zeros(6))[int(4 / DT) :]
    r = np.hypot(tab[:, 0, 0], tab[:, 1, 0])
    assert np.allclose(r, math.sqrt(mu), rtol=1e-3)
    up = np.where((tab[:-1, 0, 0] < 0) & (tab[1:, 0, 0] >= 0))[0]
    assert np.diff(up).mean() * DT == pytest.approx(1.0 / freq, rel=2e-3)


def test_convergence_rate_beta_controls_settling():
    """Larger beta converges faster to the limit cycle (thesis Figs. 12-14)."""

    def settle_time(beta):
        c = cpg.HopfCPG(cpg.HopfParams(alpha=beta, beta=beta, delta=0.0))
        tab = c.table(int(5 / DT), DT, x0=np.full(6, 0.05), y0=np.zeros(6))
        r = np.hypot(tab[:, 0, 0], tab[:, 1, 0])
        return np.argmax(r > 0.95) * DT

    assert settle_time(10.0) < settle_time(5.0) < settle_time(1.0)


@pytest.mark.parametrize("gait", ["tripod", "wave"])
@pytest.mark.parametrize("delta", [10.0, 2.0])
def test_followers_lock_to_the_configured_phase_lags(gait, delta):
    c = cpg.HopfCPG(cpg.HopfParams(delta=delta), gait)
    x, y = c.steady_state(DT)
    lags = _lags(c.table(int(2 / DT), DT, x, y))
    extra = np.angle(np.exp(1j * (lags[1:] - c.lags[1:])))
    # y-only coupling (eq. 5) settles every follower the same small angle behind its target
    assert np.ptp(extra) < math.radians(0.1)
    assert 0.0 <= extra.mean() < math.radians(5.0)


def test_tripod_groups_are_in_antiphase():
    c = cpg.HopfCPG(gait="tripod")
    x, y = c.steady_state(DT)
    lags = _lags(c.table(int(2 / DT), DT, x, y))
    group_a, group_b = lags[[0, 2, 4]], lags[[1, 3, 5]]
    diff = np.angle(np.exp(1j * (group_b.mean() - group_a.mean())))
    assert abs(abs(diff) - math.pi) < math.radians(3)


def test_gait_switch_is_continuous_and_reaches_the_new_gait():
    c = cpg.HopfCPG(gait="tripod")
    x, y = c.steady_state(DT)
    tab = c.table(int(10 / DT), DT, x, y, schedule=[(3.0, "wave"), (6.0, "tripod")])
    jumps = np.abs(np.diff(tab, axis=0)).max()
    assert jumps < 0.1  # a discontinuity would jump by O(1); one step of a 2 Hz cycle moves < 0.04
    wave = cpg.HopfCPG(gait="wave")
    w_lags = _lags(tab[int(5 / DT) : int(6 / DT)])
    t_lags = _lags(tab[int(9 / DT) :])
    assert np.allclose(np.angle(np.exp(1j * (w_lags - wave.lags)))[1:], w_lags[1] - wave.lags[1], atol=0.02)
    assert abs(np.angle(np.exp(1j * (t_lags[1] - math.pi)))) < math.radians(5)


def test_unknown_gait_is_refused():
    with pytest.raises(ValueError, match="unknown gait 'gallop'"):
        cpg.HopfCPG(gait="gallop")


def test_action_mapping_ranges_and_zero_is_mid_range():
    p0 = cpg.actions_to_params(np.zeros(30))
    assert np.allclose(p0, [[0.15, 0.15, 0.15, 0.0, 0.0]] * 6)
    lo, hi = cpg.actions_to_params(-np.ones(30)), cpg.actions_to_params(np.ones(30))
    assert np.allclose(lo, [[0, 0, 0, -0.1, -0.1]] * 6) and np.allclose(hi, [[0.3, 0.3, 0.3, 0.1, 0.1]] * 6)
    a = np.random.default_rng(0).uniform(-1, 1, 30)
    assert np.allclose(cpg.params_to_actions(cpg.actions_to_params(a)), a)
    # order per leg is k0 k1 k2 b1 b2: raising action 3 (leg 1 b1) moves only leg 1's knee bias
    a = np.zeros(30)
    a[3] = 1.0
    assert cpg.actions_to_params(a)[0, 3] == pytest.approx(0.1) and cpg.actions_to_params(a)[1, 3] == 0.0


def test_mapping_functions_eqs_9_to_11():
    params = np.tile([0.2, 0.1, 0.3, 0.05, -0.02], (6, 1))
    x = np.linspace(-1, 1, 6)
    y = np.linspace(1, -1, 6)
    u = cpg.joint_commands(x, y, params).reshape(6, 3)
    assert np.allclose(u[:, 0], cpg.HIP_SIGN * 0.2 * y)
    assert np.allclose(u[:, 1], 0.1 * x + 0.05)
    assert np.allclose(u[:, 2], 0.3 * (0.1 * x + 0.05) - 0.02)
    block = cpg.joint_commands(np.tile(x, (4, 1)), np.tile(y, (4, 1)), params)
    assert block.shape == (4, 18) and np.allclose(block[2], u.reshape(18))
