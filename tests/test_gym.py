"""The Gymnasium environment: API, reproduction of ``ncsm run`` by the expert, no truth in what an agent sees."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

from ncsm.cli import main
from ncsm.errors import ScenarioError
from ncsm.experiments.spec import load_spec, trial_scenarios
from ncsm.gym import ENV_ID, CameraSpaceReachEnv, CSMPolicy
from ncsm.gym.spaces import ActionScale
from ncsm.record import result_record
from ncsm.sim import simulate
from reachability import reachable

SWEEP = Path(__file__).parents[1] / "scenarios" / "sweep_default.toml"
SHORT = {"run": {"duration_s": 1.0}}


def _make(**kwargs) -> gymnasium.Env:
    return gymnasium.make(ENV_ID, **kwargs)


def _run(env: gymnasium.Env, actions) -> list[tuple]:
    """(observation, reward, terminated, truncated, info) of each step with the given actions."""
    return [env.step(a) for a in actions]


@pytest.fixture(scope="module")
def expert_episode():
    """Trial 3 of the default sweep, run through the env by the expert: its steps' infos and the env."""
    env = _make(scenario=SWEEP)
    policy = CSMPolicy(env)
    obs, info = env.reset(seed=3)
    infos = [info]
    actions = []
    while True:
        actions.append(policy(obs))
        obs, _reward, terminated, truncated, info = env.step(actions[-1])
        infos.append(info)
        if terminated or truncated:
            return env, infos, np.array(actions)


# ---------------------------------------------------------------- the expert


def test_expert_engages_and_reproduces_the_run_record_exactly(expert_episode):
    env, infos, _ = expert_episode
    last = infos[-1]
    assert last["status"] == "engaged" and last["is_success"]
    assert last["error_mm"]["norm"] < 1.0  # the truth, for evaluation: sub-millimetre
    # the sweep's trial 3 is the env's episode, and `ncsm run` of it gives the same record, bit for bit
    spec = load_spec(SWEEP, trials=10, base_seed=None, overrides=())
    scenario = dict(trial_scenarios(spec, [3]))[3]
    assert env.unwrapped.scenario == scenario
    expected = result_record(simulate(scenario))
    assert json.dumps(last["record"], sort_keys=True) == json.dumps(expected, sort_keys=True)
    # one step per control tick (the last one may end between ticks, on a frame's delivery)
    assert len(infos) - 1 == math.ceil(expected["time_s"] * scenario.control.rate_hz - 1e-9)
    assert [i["t"] for i in infos[:3]] == pytest.approx([0.0, 0.01, 0.02])


def test_expert_actions_stand_for_its_commands(expert_episode):
    env, infos, actions = expert_episode
    assert actions.dtype == np.float32 and np.all(np.abs(actions) < 1.0)  # the drives' limits are not reached
    assert all(i["clipped"] == 0 for i in infos)
    executed = env.unwrapped.result().wheel_rate_cmd  # rad/s, the command in force at every tick
    wheel = actions[:, :2].astype(float) * env.unwrapped.scale.wheel_rate
    np.testing.assert_allclose(wheel, executed[:len(actions)], rtol=1e-6, atol=1e-6)
    assert np.abs(wheel).max() > 1.0  # rad/s: it drove
    assert np.abs(actions[:, 2]).max() * env.unwrapped.scale.arm_rate > 0.5  # rad/s: the sweep moved the arm


def test_step_refuses_another_action_while_the_expert_drives():
    env = _make(**SHORT)
    policy = CSMPolicy(env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="attached command source"):
        env.step(policy(obs) + 0.5)
    env.step(policy(obs))
    with pytest.raises(RuntimeError, match="under way"):
        env.unwrapped.attach(None)


# ---------------------------------------------------------------- the Gymnasium API


def test_check_env_passes():
    env = _make(render_mode="rgb_array", **SHORT)
    assert isinstance(env.unwrapped, CameraSpaceReachEnv)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity")  # the points and rates are unbounded: honest
        check_env(env.unwrapped)


def test_observation_holds_the_measurements_in_their_layout():
    env = _make(**SHORT)
    obs, _info = env.reset(seed=0)
    u = env.unwrapped
    layout = u.layout
    assert (layout.n_cameras, layout.n_cues) == (2, 3) and layout.size == 3 * 2 * 4 + 4
    v = obs["observation"]
    assert np.all(v[layout.mask] == 0.0) and v[layout.theta3] == pytest.approx(math.radians(50.0))
    for _ in range(15):  # the first frame (t = 0) is delivered after the 0.1 s latency
        obs, *_ = env.step(np.zeros(3))
    v = obs["observation"]
    assert np.all(v[layout.mask] == 1.0)  # the default start sees all three cues and B in both cameras
    assert np.all(np.abs(v[layout.points]) < 1.0)  # inside the images
    assert v[layout.age] == pytest.approx(0.15 - math.ceil(1e3 / 30) * 1e-3)  # the frame of 1/30 s (on the 1 ms grid)
    # desired goal: B's image in pixels, i.e. the observation's last point of each camera, unnormalised
    xy = v[layout.points].reshape(2, 4, 2)[:, 3]
    wh = np.array([[1280, 960], [1280, 960]])
    np.testing.assert_allclose(obs["desired_goal"].reshape(2, 2), (xy + 1) / 2 * wh - 0.5, atol=1e-9)
    assert obs in env.observation_space


def test_compute_reward_is_vectorised_and_matches_success():
    env = _make(**SHORT)
    u = env.unwrapped
    rng = np.random.default_rng(1)
    desired = rng.uniform(0, 900, (5, 4))
    achieved = desired + rng.normal(0, 1.0, (5, 4))
    reward = u.compute_reward(achieved, desired, [{}] * 5)
    per_camera = np.linalg.norm((achieved - desired).reshape(5, 2, 2), axis=-1)
    np.testing.assert_allclose(reward, -per_camera.max(axis=1))
    assert reward.shape == (5,) and u.compute_reward(achieved[0], desired[0], {}).shape == ()
    env.reset(seed=0)
    _obs, reward, *_, info = env.step(np.zeros(3))
    assert reward == pytest.approx(-info["distance_px"])
    assert info["is_success"] == (info["distance_px"] < u.success_px)


def test_reset_seed_draws_the_start_like_a_sweep_trial():
    env = _make(scenario=SWEEP)
    spec = load_spec(SWEEP, trials=100, base_seed=None, overrides=())
    trials = dict(trial_scenarios(spec, [5, 77]))
    starts = {}
    for k in (5, 77):
        _obs, info = env.reset(seed=k)
        assert env.unwrapped.scenario == trials[k] and info["trial"] == k
        starts[k] = info["error_mm"]["norm"]
    assert abs(starts[5] - starts[77]) > 10.0  # mm: different starts
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first["desired_goal"], again["desired_goal"])


def test_out_of_space_actions_are_clipped_and_counted():
    wild, tame = _make(**SHORT), _make(**SHORT)
    wild.reset(seed=2)
    tame.reset(seed=2)
    for k in range(30):
        w = wild.step(np.array([2.0, -3.0, np.nan]) if k % 2 else np.array([0.5, 0.5, -0.2]))
        t = tame.step(np.array([1.0, -1.0, 0.0]) if k % 2 else np.array([0.5, 0.5, -0.2]))
        np.testing.assert_array_equal(w[0]["observation"], t[0]["observation"])
        assert w[4]["clipped"] == (3 if k % 2 else 0) and t[4]["clipped"] == 0
    assert w[4]["clipped_total"] == 45
    with pytest.raises(ValueError, match="3 components"):
        wild.step(np.zeros(2))


def test_actions_are_rates_scaled_to_the_drives():
    env = _make(**SHORT)
    obs, _ = env.reset(seed=0)
    scale = env.unwrapped.scale
    assert scale == ActionScale(wheel_rate=24.0, arm_rate=4.8)  # rad/s: 24 V / (0.05 N·m/A · gear 20 | 100)
    layout = env.unwrapped.layout
    theta0 = obs["observation"][layout.theta3]
    for _ in range(50):  # 0.5 s: wheels at 0.1 (2.4 rad/s) and −0.05 (−1.2 rad/s), arm down at 0.05 (0.24 rad/s)
        obs, *_ = env.step(np.array([0.1, -0.05, -0.05], dtype=np.float32))
    v = obs["observation"]
    np.testing.assert_allclose(v[layout.wheel_rates], [2.4, -1.2], rtol=0.05)
    assert theta0 - v[layout.theta3] == pytest.approx(0.24 * 0.5, rel=0.1)


def test_turning_away_loses_the_target_and_terminates():
    env = _make(run={"duration_s": 10.0}, control={"lost_frames": 30})  # the env's own lost-target rule
    env.reset(seed=0)
    for _k in range(1000):
        _obs, _reward, terminated, truncated, info = env.step(np.array([0.2, -0.2, 0.0]))
        if terminated:
            break
    assert info["status"] == "lost-target" and not truncated
    assert info["record"]["status"] == "lost-target"
    assert 30 / 30 < info["t"] < 6.0  # the frames without B (30 of them at 30 Hz) took at least a second


def test_time_limit_truncates_with_a_timeout_record():
    env = _make(run={"duration_s": 0.5})
    assert any(isinstance(w, TimeLimit) for w in _wrappers(env))
    env.reset(seed=0)
    for k in range(50):
        _obs, _reward, terminated, truncated, info = env.step(np.zeros(3))
        assert truncated == (k == 49) and not terminated
    assert info["record"]["status"] == "timeout" and info["record"]["time_s"] == pytest.approx(0.5)


def test_an_episode_that_drives_the_tip_into_the_wall_ends_unsafe():
    """Straight at the wall with the arm raised: the tip passes the surface's plane about 0.4 m on; the episode
    runs to its time limit and is judged like a run (``ncsm.safety``): unsafe, in the info and the record."""
    env = _make(run={"duration_s": 3.0}, start={"distance": 1.0, "bearing_deg": 0.0, "heading_deg": 0.0})
    env.reset(seed=0)
    for _k in range(300):
        _obs, _reward, terminated, truncated, info = env.step(np.array([0.5, 0.5, 0.0]))
        if terminated or truncated:
            break
    assert truncated and info["status"] == "unsafe" == info["record"]["status"]
    assert info["record"]["penetration_mm"] > 1.0


def _wrappers(env: gymnasium.Env) -> list:
    out = []
    while isinstance(env, gymnasium.Wrapper):
        out.append(env)
        env = env.env
    return out


def test_render_returns_both_camera_frames():
    env = _make(render_mode="rgb_array", start={"distance": 1.5}, **SHORT)  # near enough to see the marker's ring
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(3))
    frame = env.render()
    assert frame.shape == (480, 1280, 3) and frame.dtype == np.uint8
    grey = frame.mean(axis=-1)
    for half in (grey[:, :640], grey[:, 640:]):
        assert (half > 200).sum() > 20  # the bright cues
        assert (half < 60).sum() > 2  # the marker's dark ring
    red = (frame[..., 0] > 180) & (frame[..., 1] < 80)
    assert red[:, :640].any() and red[:, 640:].any()  # the desired goal, now that B has been seen
    plain = _make(**SHORT)
    plain.reset(seed=0)
    assert plain.render() is None  # no render_mode


# ---------------------------------------------------------------- bad input


def _run_message(tmp_path: Path, toml: str, capsys) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(toml, encoding="utf-8")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ncsm: error: ") and "\n" not in err
    return err.removeprefix("ncsm: error: ")


@pytest.mark.parametrize(("toml", "overrides"), [
    ("[vision]\nnoise_px = -1.0\n", {"vision": {"noise_px": -1.0}}),
    ("[control]\nbase = \"sideways\"\n", {"control": {"base": "sideways"}}),
    ("[colour]\nx = 1\n", {"colour": {"x": 1}}),
    ("control = 3\n", {"control": 3}),
])
def test_bad_scenario_or_override_raises_what_ncsm_run_says(tmp_path, capsys, toml, overrides):
    message = _run_message(tmp_path, toml, capsys)
    with pytest.raises(ScenarioError) as from_file:
        _make(scenario=tmp_path / "bad.toml")
    with pytest.raises(ScenarioError) as from_overrides:
        _make(**overrides)
    assert str(from_file.value) == str(from_overrides.value) == message


# ---------------------------------------------------------------- truth and belief


class SpySource:
    """A command source that keeps what the env hands it."""

    def __init__(self) -> None:
        self.handed: list = []

    def start(self, belief):
        self.handed.append(belief)

    def command(self, t, encoders, samples):
        from ncsm.control.interface import Command

        self.handed.append((t, encoders, samples))
        return Command(t, (1.0, 1.2), 0.6, 0.0, phase="spy")

    def diagnostics(self):
        return {}


def test_no_truth_reaches_an_agent_or_a_source():
    env = _make(**SHORT)
    spy = SpySource()
    env.unwrapped.attach(spy)
    obs, _info = env.reset(seed=0)
    steps = [obs]
    for _ in range(40):
        obs, *_ = env.step(env.unwrapped.source_action)
        steps.append(obs)
    sc, sim = env.unwrapped.scenario, env.unwrapped._sim
    truth = [sc, sc.platform, sc.motors, sc.arm, sc.target, sc.vision, *sc.cameras, sim, sim.plant]
    for handed in (spy.handed, steps):
        reach = reachable(handed)
        assert not any(id(o) in reach for o in truth)
    assert id(sim.plant) in reachable(env.unwrapped)  # the walk finds the plant where it is


def test_observations_do_not_depend_on_truth_the_sensors_do_not_see():
    """Rotating the target surface's normal changes the true error's components (the target frame) but not
    one measurement (ideal imaging sees B as a point): the observations must be equal, the infos not."""
    start = {"pose": [-3.4, -0.6, 10.0]}
    a = _make(start=start, **SHORT)
    b = _make(start=start, target={"normal": [-math.cos(0.3), math.sin(0.3), 0.0]}, **SHORT)
    for env in (a, b):
        env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(60):
        action = rng.uniform(-0.2, 0.2, 3)
        oa, *_, ia = a.step(action)
        ob, *_, ib = b.step(action)
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
    assert ia["error_mm"]["norm"] == pytest.approx(ib["error_mm"]["norm"])
    assert abs(ia["error_mm"]["normal"] - ib["error_mm"]["normal"]) > 100.0  # mm
