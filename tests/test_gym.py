"""The Gymnasium environments (graspsim/gym_env.py), with real gymnasium: check_env passes on both ids, an episode
with seed s and index i is attempt (s, i) of `graspsim run` (a gym loop of the oracle's grasps gives the records of
run_protocol, timings aside), the reward is the success, and a bad action is the attempt's invalid_prediction."""

from __future__ import annotations

import json
import time
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from graspsim.config import AttemptConfig, ExecutionConfig, SensorConfig
from graspsim.errors import SpecError
from graspsim.gym_env import CLOSED_LOOP_DEFAULT, CLOSED_LOOP_ID, GRASP_ID, GraspEnv
from graspsim.policy import PolicyRef, load_policy, policy_needs
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import run_protocol
from graspsim.records import ATTEMPTS_FILE, read_journal

ORACLE = load_policy(PolicyRef("oracle"))
NORMALISED = "we recommend using a symmetric and normalized space"  # pixel actions are the issue's: by design


def _action(env: gymnasium.Env) -> np.ndarray:
    """The oracle's grasp of the observation the env holds (its ground truth is in the Observation's meta)."""
    p = ORACLE.predict(env.unwrapped.observation)
    return np.array([p.u, p.v, p.angle, p.width])


def _json(record: dict) -> dict:
    """A record as attempts.jsonl holds it, less timings (tuples become lists)."""
    return json.loads(json.dumps({k: v for k, v in record.items() if k != "timings"}))


def _checked(env: gymnasium.Env) -> None:
    """check_env on the raw env, with no warning but the Box-normalisation advice."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    others = [str(w.message) for w in caught if NORMALISED not in str(w.message)]
    assert not others, others


def _run(config: AttemptConfig, attempts: int, tmp_path) -> dict[int, dict]:
    run_protocol(RunRequest(config, PolicyRef("oracle"), attempts, seed=0), tmp_path)
    return read_journal(tmp_path / ATTEMPTS_FILE)


@pytest.fixture(scope="module")
def grasp_env():
    env = gymnasium.make(GRASP_ID, needs=policy_needs(ORACLE))
    yield env
    env.close()


def test_both_ids_are_registered_and_refuse_bad_arguments_by_name():
    assert {GRASP_ID, CLOSED_LOOP_ID} <= set(gymnasium.registry)
    env = gymnasium.make(f"graspsim.gym_env:{GRASP_ID}")  # the module:id form imports the module first
    assert isinstance(env.unwrapped, GraspEnv) and env.unwrapped.config == AttemptConfig()
    assert set(env.observation_space.spaces) == {"rgb", "depth", "K", "T_world_cam"}
    assert env.action_space.shape == (4,) and env.action_space.high[0] == 639.0  # the Femto W is 640 wide
    with pytest.raises(SpecError) as err:  # checked before any attempt starts: no Rig is built here
        env.reset(options={"indx": 2})
    assert err.value.field == "reset(options['indx'])"
    with pytest.raises(SpecError, match="whole number"):
        env.reset(seed=-1)
    env.close()
    closed = AttemptConfig(sensor=SensorConfig(mount="wrist"), execution=ExecutionConfig(mode="closed-loop"))
    for kwargs, field in (
        ({"needs": ["depth", "groundtruth"]}, "needs"),
        ({"config": AttemptConfig(), "protocol": "ci-gate"}, "protocol"),
        ({"config": closed}, "config.execution.mode"),
        ({"render_mode": "rgb_array"}, "render_mode"),
    ):
        with pytest.raises(SpecError) as err, warnings.catch_warnings():
            warnings.filterwarnings("ignore", ".*initialised with render_mode")  # gymnasium's own
            gymnasium.make(GRASP_ID, **kwargs)
        assert err.value.field == field, kwargs
    moving = gymnasium.make(CLOSED_LOOP_ID, protocol="ggcnn-moving").unwrapped  # run as --mode closed-loop would
    assert moving.config.execution.mode == "closed-loop" and moving.config.scene.push_m == 0.06
    assert moving.default_seed == 0 and moving.observation_space["depth"].shape == (480, 640)
    with pytest.raises(SpecError, match="wrist"):  # ci-gate's camera is fixed overhead: no closed loop there
        gymnasium.make(CLOSED_LOOP_ID, protocol="ci-gate")


@pytest.mark.slow  # attempts
def test_check_env_passes(grasp_env):
    _checked(grasp_env)


@pytest.mark.slow  # attempts
def test_a_gym_loop_gives_the_records_of_graspsim_run(grasp_env, tmp_path):
    """Episodes in any order, by the seed's count and by options["index"], are run_protocol's attempts."""
    journal = _run(AttemptConfig(), 4, tmp_path)
    for reset_kwargs, index in (
        ({"seed": 0}, 0),
        ({}, 1),
        ({"options": {"index": 3}}, 3),
        ({"seed": 0, "options": {"index": 2}}, 2),
    ):
        obs, info = grasp_env.reset(**reset_kwargs)
        assert info["index"] == index and info["seed"] == 0
        assert np.array_equal(obs["depth"], grasp_env.unwrapped.observation.depth)
        action = _action(grasp_env)
        assert action in grasp_env.action_space
        obs, reward, terminated, truncated, info = grasp_env.step(action)
        assert terminated and not truncated and obs in grasp_env.observation_space
        assert info["record"] == _json(journal[index])  # outcome, scenario, prediction, pose, physics, error
        assert set(grasp_env.unwrapped.record) == set(journal[index])  # timings included
        assert reward == (1.0 if journal[index]["outcome"]["success"] else 0.0)
    assert any(r["outcome"]["success"] for r in journal.values())
    with pytest.raises(RuntimeError, match="reset"):
        grasp_env.step(action)  # the episode has ended


@pytest.mark.slow  # attempts (no execution: every one is refused before the arm moves)
def test_a_bad_action_is_the_attempts_invalid_prediction(grasp_env):
    space = grasp_env.action_space
    good = None
    for bad, why in (
        (np.array([np.nan, 100.0, 0.0, 40.0]), "u is nan"),
        (np.array([space.high[0] + 5.0, 100.0, 0.0, 40.0]), "outside"),
        (np.array([320.0, 280.0, 0.0, 0.0]), "width"),
        (np.array([320.0, 280.0, 0.0]), "expected a GraspPrediction"),
        ("grasp", "expected a GraspPrediction"),
    ):
        grasp_env.reset(seed=0, options={"index": 1})
        good = good if good is not None else _action(grasp_env)
        obs, reward, terminated, _, info = grasp_env.step(bad)
        assert terminated and reward == 0.0 and obs in grasp_env.observation_space
        assert info["record"]["outcome"]["category"] == "invalid_prediction", bad
        assert why in info["record"]["error"]
    grasp_env.reset(seed=0, options={"index": 1})  # a GraspPrediction is taken as it is: the same grasp
    _, _, _, _, info = grasp_env.step(ORACLE.predict(grasp_env.unwrapped.observation))
    assert info["record"]["prediction"] == {"u": good[0], "v": good[1], "angle": good[2], "width": good[3]} | {
        "quality": 1.0,
        "height": None,
    }


@pytest.mark.slow  # closed-loop attempts
def test_the_closed_loop_env_passes_check_env_and_its_episodes_are_the_runs_attempts(tmp_path):
    """Each step a (re-)prediction of the wrist camera's latest view, reward 0 until the executor finishes."""
    journal = _run(CLOSED_LOOP_DEFAULT, 1, tmp_path)
    env = gymnasium.make(CLOSED_LOOP_ID, needs={"rgb", "depth", "ground_truth"})
    assert "rgb" in env.observation_space.spaces
    env.reset(seed=0, options={"index": 3})  # left unanswered: the next reset abandons it
    obs, info = env.reset(seed=0)
    rewards, captures = [], [info["capture"]]
    while True:
        obs, reward, terminated, truncated, info = env.step(_action(env))
        rewards.append(reward)
        if terminated:
            break
        captures.append(info["capture"])
        assert obs in env.observation_space and not truncated
    expected = journal[0]
    assert info["record"] == _json(expected)
    assert len(rewards) == 1 + expected["closed_loop"]["count"] and captures == list(range(len(rewards)))
    assert rewards[-1] == float(expected["outcome"]["success"]) and not any(rewards[:-1])
    _checked(env)
    env.close()


@pytest.mark.slow  # a Rig (no execution: the attempts end at the policy)
def test_an_agent_slower_than_the_policy_timeout_is_the_attempts_policy_error():
    """The agent's time to answer is policy.predict's, as in a run; a stale answer goes nowhere, and the next
    episode is its own attempt."""
    config = AttemptConfig(execution=ExecutionConfig(policy_timeout_s=0.2))
    env = gymnasium.make(GRASP_ID, config=config, needs=["depth"])
    env.reset(seed=0)
    time.sleep(0.5)
    _, reward, terminated, _, info = env.step(np.array([320.0, 280.0, 0.0, 40.0]))
    assert terminated and reward == 0.0 and info["record"]["outcome"]["category"] == "policy_error"
    assert info["record"]["outcome"]["measurements"] == {"policy_timeout_s": 0.2}
    env.reset(seed=0)
    time.sleep(0.5)  # timed out, unanswered: the next reset abandons it
    _, info = env.reset(seed=0, options={"index": 1})
    _, _, terminated, _, info = env.step(np.array([320.0, 280.0, 0.0, np.nan]))
    assert terminated and info["index"] == 1 and info["record"]["outcome"]["category"] == "invalid_prediction"
    env.close()
