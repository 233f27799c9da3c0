"""HexapodTrajectory-v0: the robot stands and walks, observations, reward, termination, determinism."""

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hexpipe.sim.env as henv
from hexpipe.sim.robot import RobotParams, build_model


@pytest.fixture(scope="module")
def walk30():
    """The nominal gait (zero actions) for 30 s from the goal line, all observations on."""
    env = henv.HexapodTrajectoryEnv("ABCDEFG", episode_seconds=30.0)
    obs0, _ = env.reset(seed=0, options={"start_offset": 0.0})
    infos, contacts, obs = [], [], [obs0]
    while True:
        o, r, term, trunc, info = env.step(np.zeros(30, dtype=np.float32))
        info["reward"] = r
        infos.append(info)
        contacts.append(env.contact_flags)
        obs.append(o)
        if term or trunc:
            break
    return env, infos, np.array(contacts), np.array(obs)


def test_model_matches_the_fire_ant_numbers():
    p = RobotParams()
    m = build_model(p)
    assert m.opt.timestep <= 0.0025
    assert p.total_mass == pytest.approx(1.49, abs=0.01)
    assert sum(m.body_mass) == pytest.approx(p.total_mass, rel=1e-6)
    assert p.leg_length == pytest.approx(0.385)
    assert m.nu == 18 and m.njnt == 19  # 18 hinges + the free joint
    # only tips and the torso can touch the floor
    colliding = {m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]}
    assert colliding == {"floor", "torso"} | {f"{leg}_tip" for leg in ("LF", "LM", "LR", "RR", "RM", "RF")}


def test_nominal_gait_walks_forward_straight_without_termination(walk30):
    _, infos, _, _ = walk30
    last = infos[-1]
    assert len(infos) == 1200 and last["time"] == pytest.approx(30.0)
    speed = last["x"] / last["time"]
    assert 0.1 <= speed <= 0.35
    assert max(abs(math.degrees(i["yaw_unwrapped"])) for i in infos) < 20
    assert abs(last["y"]) < 0.5


def test_tripod_keeps_three_feet_down(walk30):
    _, _, contacts, _ = walk30
    assert (contacts[40:].sum(axis=1) >= 3).mean() >= 0.95
    # and it is a gait: every leg lifts off for part of the cycle
    assert (contacts[40:].mean(axis=0) < 0.9).all()


def test_stands_without_sinking_or_jitter():
    """Stepping with all amplitudes at zero: the robot stands still on six tips."""
    env = henv.HexapodTrajectoryEnv("", episode_seconds=4.0)
    env.reset(seed=0, options={"start_offset": 0.0})
    stand = np.array([-1, -1, -1, 0, 0] * 6, dtype=np.float32)  # k = 0: no oscillation, no bias
    z, xy = [], []
    for _ in range(160):
        _, _, term, _, info = env.step(stand)
        z.append(info["z"])
        xy.append((info["x"], info["y"]))
        assert not term
    z = np.array(z[120:])  # the last second, after the drop and the servo filters have settled
    assert np.ptp(z) < 1e-4  # no jitter: < 0.1 mm vertical motion
    tips = [env.model.site(f"{leg}_tip").id for leg in ("LF", "LM", "LR", "RR", "RM", "RF")]
    penetration = env.robot.tip_radius - env.data.site_xpos[tips, 2]
    assert (penetration < 0.002).all()  # rubber tips sink < 2 mm into the floor
    # the rest of the drop below the rigid-leg stand height is servo compliance (kp = 15 N·m/rad)
    assert env.robot.stand_height() - 0.008 < z.mean() < env.robot.stand_height()
    assert np.ptp(np.array(xy[120:]), axis=0).max() < 2e-4  # no creeping
    assert env.contact_flags.sum() == 6


def test_nominal_height_constant_is_the_nominal_gaits_mean(walk30):
    env, infos, _, obs = walk30
    mean_z = np.mean([i["z"] for i in infos[40:]])
    assert mean_z == pytest.approx(henv.NOMINAL_HEIGHT, abs=0.002)
    # h (reward and observation E) is the centre of the body's underside: half the thickness lower
    mean_h = np.mean([i["height"] for i in infos[40:]])
    assert mean_h == pytest.approx(henv.NOMINAL_UNDERSIDE_HEIGHT, abs=0.001)
    assert mean_z - mean_h == pytest.approx(env.robot.body_thickness / 2, abs=1e-4)
    e = obs[41:, env.observation_structure["body_height"]][:, 0] * henv.HEIGHT_SCALE
    assert np.allclose(e, [i["height"] for i in infos[40:]], atol=1e-6)


def test_torques_stay_within_servo_limits(walk30):
    env, _, _, obs = walk30
    a = obs[40:, env.observation_structure["joint_torque"]] * henv.TORQUE_SCALE
    assert np.abs(a).max() <= env.robot.torque_limit + 1e-6


def test_reward_terms_add_up(walk30):
    _, infos, _, _ = walk30
    for i in infos[::50]:
        terms = [v for k, v in i.items() if k.startswith("reward_")]
        assert len(terms) == 5
        assert sum(terms) == pytest.approx(i["reward"], abs=1e-9)
    alive = sum(i["reward_alive"] for i in infos)
    assert alive == pytest.approx(1000.0)  # C5 over a full episode
    # the thesis form at its own Ts: k = 1, every term but the constant counts once per step, unscaled
    assert infos[100]["reward_forward"] == pytest.approx(50 * infos[100]["forward_velocity"])
    assert infos[100]["reward_height"] == pytest.approx(-50 * abs(infos[100]["height"] - henv.NOMINAL_UNDERSIDE_HEIGHT))


def _zero_action_returns(control_dt: float, offsets, **kw) -> list[float]:
    env = henv.HexapodTrajectoryEnv("", episode_seconds=15.0, control_dt=control_dt, **kw)
    returns = []
    for y0 in offsets:
        env.reset(seed=0, options={"start_offset": float(y0)})
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(np.zeros(30))
            total, done = total + r, term or trunc
        returns.append(total)
    return returns


def test_zero_action_earns_the_thesis_failure_level_at_any_ts():
    """SPEC §4: the nominal gait from starts -1..1 m averages ~ -10 800 (the thesis's failed runs), the
    same within 10 % at Ts = 0.1 s, and walking on the line from offset 0 earns several thousand."""
    offsets = np.linspace(-1.0, 1.0, 9)
    fine = _zero_action_returns(0.025, offsets)
    coarse = _zero_action_returns(0.1, offsets)
    assert -12000 < np.mean(fine) < -9500
    assert np.mean(coarse) == pytest.approx(np.mean(fine), rel=0.10)
    assert fine[4] > 4000 and coarse[4] > 4000  # offset 0
    assert min(fine) < -20000  # 1 m off the line all episode long


def test_ts_weighted_form_is_selectable():
    env = henv.HexapodTrajectoryEnv("", episode_seconds=1.0, reward_form="ts_weighted")
    env.reset(seed=0, options={"start_offset": 0.5})
    _, _, _, _, info = env.step(np.zeros(30))
    assert info["reward_offset"] == pytest.approx(-0.025 * 50 * abs(info["offset"]))
    assert info["reward_forward"] == pytest.approx(0.025 * 50 * info["forward_velocity"])
    assert sum(_zero_action_returns(0.1, [0.0], reward_form="ts_weighted")) > 0
    with pytest.raises(ValueError, match="reward_form"):
        henv.HexapodTrajectoryEnv("", reward_form="matlab")


def test_offset_penalty_and_observation_follow_the_goal_line():
    env = henv.HexapodTrajectoryEnv("C", episode_seconds=1.0)
    obs, info = env.reset(seed=0, options={"start_offset": 1.0})
    assert info["offset"] == pytest.approx(1.0, abs=1e-6)
    assert obs[env.observation_structure["offset"]][0] == pytest.approx(math.tanh(0.5), abs=1e-6)
    _, _, _, _, info = env.step(np.zeros(30))
    assert info["reward_offset"] == pytest.approx(-50 * abs(info["offset"]))
    # a goal line along +y through (2, 0): offset is measured in its frame
    options = {"goal_point": (2.0, 0.0), "goal_direction": math.pi / 2, "start_offset": 0.3}
    obs, info = env.reset(seed=0, options=options)
    assert info["x"] == pytest.approx(2.0 - 0.3) and info["y"] == pytest.approx(0.0, abs=1e-9)
    assert info["offset"] == pytest.approx(0.3) and info["heading"] == pytest.approx(0.0, abs=1e-9)
    quat = obs[env.observation_structure["body_tilt"]]
    assert np.allclose(quat, [1, 0, 0, 0], atol=1e-6)  # aligned with the goal line


def test_tilt_scale_multiplies_the_quaternion_vector_part():
    """Same trajectory (the env step does not depend on the gain); w stays, x, y, z are ×4 then saturated."""
    raw, scaled = (
        henv.HexapodTrajectoryEnv("C", episode_seconds=2.0),
        henv.HexapodTrajectoryEnv("C", episode_seconds=2.0, tilt_scale=4.0),
    )
    sl = raw.observation_structure["body_tilt"]
    a, _ = raw.reset(seed=3, options={"heading": 0.3})
    b, _ = scaled.reset(seed=3, options={"heading": 0.3})
    for _ in range(20):
        qa, qb = a[sl], b[sl]
        assert qb[0] == pytest.approx(qa[0], abs=1e-6)
        assert np.allclose(qb[1:], np.clip(4.0 * qa[1:], -1, 1), atol=1e-5)
        assert abs(qa[3]) > 0.1  # the heading shows in z = sin(yaw / 2)
        a, *_ = raw.step(np.zeros(30))
        b, *_ = scaled.step(np.zeros(30))


def test_upside_down_robot_terminates():
    import mujoco

    env = henv.HexapodTrajectoryEnv("", episode_seconds=5.0)
    env.reset(seed=0)
    env.data.qpos[2] = 0.3
    env.data.qpos[3:7] = [0.0, 1.0, 0.0, 0.0]  # 180° roll
    mujoco.mj_forward(env.model, env.data)
    _, _, terminated, truncated, info = env.step(np.zeros(30))
    assert terminated and not truncated
    assert abs(info["roll"]) > math.pi / 2


def test_spinning_past_360_degrees_terminates():
    env = henv.HexapodTrajectoryEnv("", episode_seconds=60.0)
    env.reset(seed=0, options={"start_offset": 0.0})
    turn = np.zeros((6, 5))
    turn[:3] = [0.3, 0.15, 0.15, 0, 0]  # full hip amplitude on the left,
    turn[3:] = [0.0, 0.15, 0.15, 0, 0]  # none on the right: turns on the spot
    from hexpipe.sim.cpg import params_to_actions

    a = params_to_actions(turn)
    for _ in range(2400):
        _, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert term and abs(info["yaw_unwrapped"]) > 2 * math.pi


@pytest.mark.parametrize("letters", ["".join(c) for n in range(8) for c in itertools.combinations("ABCDEFG", n)])
def test_observation_size_for_every_subset(letters):
    sizes = dict(A=18, B=3, C=4, D=3, E=1, F=6, G=12)
    assert henv.observation_size(letters) == 73 + sum(sizes[c] for c in letters)


@pytest.mark.parametrize("letters", ["", "C", "BCDE", "ABCDEFG"])
def test_observations_in_bounds_and_structured(letters):
    env = gym.make(henv.ENV_ID, observations=letters, episode_seconds=2.0)
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    assert obs.shape == (
        73
        + sum(
            u.observation_structure[g].stop - u.observation_structure[g].start
            for g in list(u.observation_structure)[5:]
        ),
    )
    assert list(u.observation_structure)[:5] == ["joint_angle", "joint_velocity", "hopf_x", "previous_action", "offset"]
    assert u.observation_structure[list(u.observation_structure)[-1]].stop == u.obs_size
    rng = np.random.default_rng(0)
    for _ in range(80):
        a = rng.uniform(-1, 1, 30).astype(np.float32)
        obs, _, term, trunc, _ = env.step(a)
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert np.allclose(obs[u.observation_structure["previous_action"]], a, atol=1e-6)
        if term or trunc:
            break


@pytest.mark.parametrize("letters", ["", "CE", "ABCDEFG"])
def test_gymnasium_env_checker(letters):
    check_env(henv.HexapodTrajectoryEnv(letters, episode_seconds=1.0), skip_render_check=True)


def test_same_seed_same_trajectory():
    def rollout(seed):
        env = henv.HexapodTrajectoryEnv("ABCDEFG", episode_seconds=3.0)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(1)
        out = [obs]
        for _ in range(60):
            obs, r, *_ = env.step(rng.uniform(-1, 1, 30))
            out.append(np.append(obs, r))
        return np.concatenate(out)

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_start_offset_is_uniform_in_range():
    env = henv.HexapodTrajectoryEnv("", episode_seconds=1.0)
    offsets = [env.reset(seed=s)[1]["offset"] for s in range(200)]
    assert min(offsets) >= -1.0 and max(offsets) <= 1.0
    assert min(offsets) < -0.8 and max(offsets) > 0.8 and abs(np.mean(offsets)) < 0.15


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"observations": "AX"}, "unknown letter"),
        ({"observations": "AAB"}, "repeated letter"),
        ({"control_dt": 0.026}, "multiple of the physics step"),
        ({"episode_seconds": 0}, "episode_seconds"),
        ({"render_mode": "human"}, "render_mode"),
        ({"tilt_scale": 0.0}, "tilt_scale"),
    ],
)
def test_bad_arguments_are_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        henv.HexapodTrajectoryEnv(**kwargs)


def test_bad_reset_option_is_a_value_error():
    env = henv.HexapodTrajectoryEnv("")
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"start_ofset": 0.2})
    with pytest.raises(ValueError, match="unknown gait"):
        env.reset(seed=0, options={"gait_schedule": [(1.0, "gallop")]})


def test_render_rgb_array():
    env = henv.HexapodTrajectoryEnv("", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as exc:  # no OpenGL backend on this machine
        pytest.skip(f"no offscreen GL backend: {exc}")
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 5
    env.close()


def test_servo_filter_block_equals_the_step_by_step_recursion():
    f = henv.ServoFilter(tau=0.05, dt=0.0025, n=10)
    rng = np.random.default_rng(0)
    u, state = rng.normal(size=(10, 18)), rng.normal(size=(2, 18))
    f1, f2, out = state[0].copy(), state[1].copy(), []
    for uk in u:
        f1 = f1 + f.gain * (uk - f1)
        f2 = f2 + f.gain * (f1 - f2)
        out.append(f2)
    targets, new = f.run(u, state)
    assert np.allclose(targets, out, atol=1e-12) and np.allclose(new, [f1, f2], atol=1e-12)
    # unit step: the two-stage response 1 - (1 + t/τ)e^(-t/τ) of H(s) = 1/(τs+1)², sampled exactly
    t = 0.0025 * np.arange(1, 11)
    step, _ = f.run(np.ones((10, 1)), np.zeros((2, 1)))
    assert np.allclose(step[:, 0], 1 - (1 + t / 0.05) * np.exp(-t / 0.05), atol=0.02)


def test_env_commands_match_the_mapping_functions():
    from hexpipe.sim import cpg

    env = henv.HexapodTrajectoryEnv("")
    env.reset(seed=0)
    for _ in range(7):  # somewhere into the oscillators' table
        env.step(np.zeros(30))
    rows = slice(env._k + 1, env._k + 1 + env.substeps)
    x, y = env._table[rows, 0], env._table[rows, 1]
    for seed in (2, 3):
        a = np.random.default_rng(seed).uniform(-1, 1, 30)
        ref = np.clip(cpg.joint_commands(x, y, cpg.actions_to_params(a)), -env._joint_range, env._joint_range)
        got = env._commands(a)
        assert got.shape == (env.substeps, 18) and np.allclose(got, ref, rtol=0, atol=1e-15)
        assert got.flags.f_contiguous and not got.flags.c_contiguous  # the layout the servo filter has always had


def test_set_goal_moves_the_frame_mid_episode():
    env = henv.HexapodTrajectoryEnv("C", episode_seconds=5.0)
    env.reset(seed=0, options={"start_offset": 0.8})
    for _ in range(20):
        _, _, _, _, info = env.step(np.zeros(30))
    # a new line through the robot, at 90° to its heading: offset 0, heading -90°
    obs = env.set_goal((info["x"], info["y"]), info["yaw"] + math.pi / 2)
    _, _, _, _, info2 = env.step(np.zeros(30))
    assert abs(info2["offset"]) < 0.02
    assert info2["heading"] == pytest.approx(-math.pi / 2, abs=0.05)
    assert obs[env.observation_structure["offset"]][0] == pytest.approx(0.0, abs=1e-6)


def test_import_hexpipe_registers_the_env():
    """gymnasium.make works after a bare `import hexpipe` (issue 16), without importing hexpipe.sim.env first."""
    import subprocess
    import sys

    code = (
        "import sys, gymnasium, hexpipe; assert 'mujoco' not in sys.modules; "
        "env = gymnasium.make(hexpipe.ENV_ID, observations='C'); print(env.observation_space.shape)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "(77,)"


# -- scenario options (issue 17) -----------------------------------------------------------------------


def _rollout(env, steps: int, seed: int = 0, action=None):
    obs, info = env.reset(seed=seed, options={"start_offset": 0.3})
    out = []
    for _ in range(steps):
        a = np.zeros(30) if action is None else action
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            break
    return out


def test_sensor_noise_has_its_std_and_leaves_the_reward_alone():
    sigma = 0.01  # m on the body height
    clean = henv.HexapodTrajectoryEnv(observations="E", episode_seconds=10.0)
    noisy = henv.HexapodTrajectoryEnv(observations="E", episode_seconds=10.0, sensor_noise={"body_height": sigma})
    a, b = _rollout(clean, 400), _rollout(noisy, 400)
    e = noisy.observation_structure["body_height"].start
    err = np.array([o[e] * henv.HEIGHT_SCALE - i["height"] for o, _, i in b])
    assert abs(err.mean()) < 3 * sigma / math.sqrt(len(err)) + 1e-6
    assert err.std() == pytest.approx(sigma, rel=0.1)
    assert [r for _, r, _ in a] == [r for _, r, _ in b]  # the reward uses the true state
    assert [i["height"] for _, _, i in a] == [i["height"] for _, _, i in b]
    clean_err = np.array([o[e] * henv.HEIGHT_SCALE - i["height"] for o, _, i in a])
    assert np.abs(clean_err).max() < 1e-6  # float32 rounding only
    with pytest.raises(ValueError, match="unknown group"):
        henv.HexapodTrajectoryEnv(sensor_noise={"lidar": 0.1})
    with pytest.raises(ValueError, match="probability"):
        henv.HexapodTrajectoryEnv(sensor_noise={"contact_false_positive": 2.0})


def test_contact_flips_and_bias_drift_follow_their_rates():
    env = henv.HexapodTrajectoryEnv(
        observations="F",
        sensor_noise={"contact_false_positive": 1.0, "contact_false_negative": 1.0},
        bias_drift={"body_angular_velocity": 0.02},
    )
    clean = henv.HexapodTrajectoryEnv(observations="F")
    f = env.observation_structure["ground_contact"]
    for (o, _, _), (c, _, _) in zip(_rollout(env, 40), _rollout(clean, 40), strict=True):
        assert (o[f] == 1 - c[f]).all()  # certain flips invert every switch
    # the bias is a random walk: after n steps its std is sigma * sqrt(n * Ts)
    samples = []
    for seed in range(200):
        env.reset(seed=seed)
        for _ in range(100):
            env._drift()
        samples.append(env._bias["body_angular_velocity"])
    assert np.std(samples) == pytest.approx(0.02 * math.sqrt(100 * env.control_dt), rel=0.1)


def test_start_heading_is_uniform_in_its_range():
    r = 0.5
    env = henv.HexapodTrajectoryEnv(start_heading_range=r)
    h = np.array([env.reset(seed=s)[1]["heading"] for s in range(2000)])
    assert h.min() >= -r - 1e-3 and h.max() <= r + 1e-3
    assert abs(h.mean()) < 0.03 and h.std() == pytest.approx(r / math.sqrt(3), rel=0.06)
    # off (the default): every start heads along the line, and the start offsets are the default's
    plain = henv.HexapodTrajectoryEnv()
    assert all(abs(plain.reset(seed=s)[1]["heading"]) < 1e-6 for s in range(20))
    offsets = [henv.HexapodTrajectoryEnv(start_heading_range=0.0).reset(seed=s)[1]["offset"] for s in range(5)]
    assert offsets == [plain.reset(seed=s)[1]["offset"] for s in range(5)]


def test_a_frozen_leg_does_not_move_and_a_limp_leg_is_soft():
    env = henv.HexapodTrajectoryEnv(damaged_leg="LM", damage="frozen")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    j = slice(env._qpos.start + 3, env._qpos.start + 6)  # LM = leg 2: joints 3..5
    q0 = env.data.qpos[j].copy()
    for _ in range(60):
        env.step(rng.uniform(-1, 1, 30))
        assert np.array_equal(env.data.qpos[j], q0)
    limp = henv.HexapodTrajectoryEnv(damaged_leg="RF", damage="limp", limp_factor=0.1)
    a = limp.model.actuator("RF_knee").id
    base = henv.HexapodTrajectoryEnv().model
    assert limp.model.actuator_gainprm[a, 0] == pytest.approx(0.1 * base.actuator_gainprm[a, 0])
    assert base.actuator_gainprm[a, 0] == pytest.approx(15.0)  # the shared model is untouched
    with pytest.raises(ValueError, match="damaged_leg"):
        henv.HexapodTrajectoryEnv(damaged_leg="XX")


def test_a_payload_shifts_the_centre_of_mass_as_computed():
    mp, p = 0.3, (0.05, 0.0, 0.02)
    base = henv.HexapodTrajectoryEnv()
    env = henv.HexapodTrajectoryEnv(payload_mass=mp, payload_offset=p)
    for e in (base, env):
        e.reset(seed=0, options={"start_offset": 0.0})
    mass0 = float(base.model.body_subtreemass[0])
    assert float(env.model.body_subtreemass[0]) == pytest.approx(mass0 + mp)
    torso = base.model.body("torso").id
    world_p = base.data.xpos[torso] + base.data.xmat[torso].reshape(3, 3) @ np.array(p)
    expected = (mass0 * base.data.subtree_com[0] + mp * world_p) / (mass0 + mp)
    assert np.allclose(env.data.subtree_com[0], expected, atol=1e-9)


def test_rough_ground_has_its_rms_and_the_nominal_gait_still_walks():
    rough = henv.HexapodTrajectoryEnv(terrain_rms=0.005, terrain_correlation=0.2, terrain_seed=3, episode_seconds=10.0)
    z = rough.terrain_heights
    assert z.std() == pytest.approx(0.005, rel=1e-6) and abs(z.mean()) < 1e-12
    # the correlation length: neighbours one length apart are correlated about 1/e
    lag = int(round(0.2 / henv.TERRAIN_CELL))
    rho = np.corrcoef(z[:, :-lag].ravel(), z[:, lag:].ravel())[0, 1]
    assert 0.25 < rho < 0.5
    assert not np.array_equal(z, henv.HexapodTrajectoryEnv(terrain_rms=0.005, terrain_seed=4).terrain_heights)
    flat = henv.HexapodTrajectoryEnv(episode_seconds=10.0)
    dist = {}
    for name, env in (("flat", flat), ("rough", rough)):
        steps = _rollout(env, 400)
        assert len(steps) == 400 and not steps[-1][2].get("terminated", False)
        dist[name] = steps[-1][2]["x"]
        assert abs(steps[-1][2]["height"] - henv.NOMINAL_UNDERSIDE_HEIGHT) < 0.03  # height above the ground
    assert dist["rough"] > 0.8 * dist["flat"] > 1.0
    slope = henv.HexapodTrajectoryEnv(terrain_slope=0.05)
    assert slope.ground_height(2.0, 0.0) == pytest.approx(2.0 * math.tan(0.05), rel=1e-6)
    assert flat.terrain_heights is None and flat.ground_height(1.0, 2.0) == 0.0


@pytest.mark.parametrize("control_dt, damaged_leg", [(0.025, None), (0.1, None), (0.025, "RM")])
def test_contact_latch_is_the_maximum_over_the_control_steps_physics_steps(monkeypatch, control_dt, damaged_leg):
    """The latched contact switches (``contact_flags``, observation F) read MuJoCo's touch-sensor history;
    they must equal a latch taken by hand after every physics step of the control step."""
    import mujoco

    env = henv.HexapodTrajectoryEnv("F", control_dt=control_dt, damaged_leg=damaged_leg)
    seen, step = [], mujoco.mj_step

    def latching_step(m, d):
        step(m, d)
        seen.append(d.sensordata[env._touch].copy())

    monkeypatch.setattr(mujoco, "mj_step", latching_step)
    env.reset(seed=4)
    flips = 0
    for a in np.random.default_rng(5).uniform(-1, 1, (60, 30)).astype(np.float32):
        seen.clear()
        obs, _, term, _, _ = env.step(a)
        assert len(seen) == env.substeps
        by_hand = np.max(seen, axis=0)
        assert np.array_equal(env._touch_max, np.maximum(by_hand, 0.0))
        assert np.array_equal(env.contact_flags, (by_hand > 0).astype(float))
        assert np.array_equal(obs[env.observation_structure["ground_contact"]], (by_hand > 0).astype(np.float32))
        flips += int(((np.array(seen) > 0).any(axis=0) != (seen[-1] > 0)).any())  # a tip that lifted mid-step
        if term:
            break
    assert flips > 0  # the latch mattered: some tip touched during a control step but not at its end


def test_a_copied_env_walks_on_as_the_original_with_its_own_state():
    """copy.deepcopy and pickle mid-episode: the copy makes its own views of its own MjData and buffers."""
    import copy
    import pickle

    env = henv.HexapodTrajectoryEnv("ABCDEFG")
    env.reset(seed=1)
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 30)).astype(np.float32)
    for a in actions[:10]:
        env.step(a)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    for c in copies:
        assert np.shares_memory(c._d_qpos, c.data.qpos) and not np.shares_memory(c._d_qpos, env.data.qpos)
        assert np.shares_memory(c._cmd, c._cmd_t) and np.shares_memory(c._obs_parts["joint_angle"], c._obs)
    for a in actions[10:]:
        want = env.step(a)[0]
        for c in copies:
            assert c.step(a)[0].tobytes() == want.tobytes()


# The env's numbers at the behaviour version in tests/data/env_reference.json: a guard for speed work,
# which must leave every trajectory as it was. Regenerate the file (python -m tests.test_env) only with a
# deliberate behaviour change, and bump hexpipe.sim.versions.BEHAVIOUR_VERSION with it.
REFERENCE_CASES = {
    "all_ts0.025_goal_turned": ({"observations": "ABCDEFG"}, {"goal_direction": 0.7, "goal_point": (0.3, -0.2)}),
    "all_ts0.1": ({"observations": "ABCDEFG", "control_dt": 0.1}, {}),
    "noisy_frozen_leg": (
        {
            "observations": "CFG",
            "sensor_noise": {"joint_angle": 0.01, "body_tilt": 0.02, "contact_false_positive": 0.05},
            "bias_drift": {"body_angular_velocity": 0.01},
            "damaged_leg": "LM",
        },
        {},
    ),
    "rough_payload_limp_leg_wave": (
        {
            "observations": "BDE",
            "terrain_rms": 0.02,
            "payload_mass": 0.3,
            "payload_offset": (0.05, 0.0, 0.02),
            "damaged_leg": "RF",
            "damage": "limp",
        },
        {"gait_schedule": [(0.4, "wave")]},
    ),
    "goal_moved_mid_episode": ({"observations": "ACF"}, {"start_offset": 0.3, "set_goal": (20, (0.2, 0.1), -0.6)}),
}


def reference_summary(kwargs: dict, options: dict, steps: int = 40) -> dict:
    """Return, summed reward terms, the last observation and the torso's qpos after ``steps`` random actions
    (``options``' ``set_goal``: (step, point, direction) moves the goal line before that step)."""
    env = henv.HexapodTrajectoryEnv(**kwargs)
    options = dict(options)
    switch = options.pop("set_goal", None)
    obs, _ = env.reset(seed=3, options=options)
    total, terms = 0.0, {}
    for i, a in enumerate(np.random.default_rng(1).uniform(-1.2, 1.2, (steps, 30)).astype(np.float32)):
        if switch is not None and i == switch[0]:
            env.set_goal(switch[1], switch[2])
        obs, r, term, trunc, info = env.step(a)
        total += r
        for k, v in info.items():
            if k.startswith("reward_"):
                terms[k] = terms.get(k, 0.0) + v
        assert not (term or trunc)
    return {"return": total, **terms, "obs": obs.tolist(), "torso_qpos": env.data.qpos[:7].tolist()}


def test_env_trajectories_match_the_reference():
    """Five configurations (all observations at Ts 25 ms on a turned goal line; Ts 0.1 s; sensor noise and
    a frozen leg; rough ground, a payload, a limp leg and a gait switch; the goal moved mid-episode), 40
    random control steps each, against the numbers recorded in tests/data. A change of behaviour fails it
    (a servo time constant 2e-6 relative off does). Last-bit differences, as another CPU's BLAS or SIMD
    kernels may give, pass: a one-ulp change of the filter state grew to at most 6e-16 in qpos over
    these 40 steps (measured in session 10), far inside the tolerance."""
    import json
    from pathlib import Path

    reference = json.loads((Path(__file__).parent / "data" / "env_reference.json").read_text())
    assert sorted(reference) == sorted(REFERENCE_CASES)
    for name, (kwargs, options) in REFERENCE_CASES.items():
        got, want = reference_summary(kwargs, options), reference[name]
        assert sorted(got) == sorted(want), name
        for key in want:
            assert np.allclose(got[key], want[key], rtol=1e-6, atol=1e-9), (name, key)


if __name__ == "__main__":  # regenerate tests/data/env_reference.json (see REFERENCE_CASES)
    import json
    from pathlib import Path

    out = {name: reference_summary(kw, opts) for name, (kw, opts) in REFERENCE_CASES.items()}
    (Path(__file__).parent / "data" / "env_reference.json").write_text(json.dumps(out, indent=1) + "\n")
