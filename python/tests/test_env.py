"""The Gymnasium environments against irlab's own transition table and SPEC §1."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import irlab
import irlab.gym
from conftest import cli

AFFORDANCES = [None, "oracle", "learned"]


@pytest.fixture(scope="module")
def transitions(irlab_bin):
    """`irlab env --format csv`: next state of every (state, action), -1 for the failed state."""
    lines = cli(irlab_bin, "env", "--format", "csv").stdout.splitlines()
    assert lines[0] == "state,action,next_state,action_name,failure"
    next_state = {}
    for line in lines[1:]:
        # The failure reason (last) may hold commas; the first three cells are numbers.
        state, action, after, _ = line.split(",", 3)
        next_state[(int(state), int(action))] = int(after) if int(after) >= 0 else 46
    assert len(next_state) == 45 * 8
    return next_state


@pytest.mark.parametrize("affordances", AFFORDANCES)
def test_check_env_passes_without_warnings(affordances):
    env = gymnasium.make("irlab/TableCleaning-v0", affordances=affordances)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    assert env.observation_space == gymnasium.spaces.Discrete(47)
    assert env.action_space == gymnasium.spaces.Discrete(8)


@pytest.mark.parametrize("masked", [False, True])
def test_random_steps_follow_the_transition_table(transitions, masked):
    env = gymnasium.make("irlab/TableCleaning-v0", affordances="oracle" if masked else None)
    rng = np.random.default_rng(17)
    obs, info = env.reset(seed=17)
    assert obs == 0 and ("action_mask" in info) == masked
    steps = 0
    ended = {"success": 0, "failure": 0}
    while steps < 10_000:
        mask = info["action_mask"] if masked else None
        if masked:
            assert mask.dtype == np.int8 and mask.shape == (8,)
        action = int(env.action_space.sample(mask=mask)) if masked else int(rng.integers(8))
        before = int(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        expected = transitions[(before, action)]
        assert obs == expected, (before, action)
        # SPEC §1: +1 entering the final state, -1 the failed state, -0.01 otherwise.
        assert reward == {45: 1.0, 46: -1.0}.get(expected, -0.01)
        assert terminated == (expected in (45, 46))
        assert not truncated
        assert isinstance(info["description"], str) and isinstance(info["variables"], dict)
        if masked:
            # The oracle affords exactly the actions that do not fail.
            assert expected != 46
            ok = [a for a in range(8) if transitions.get((int(obs), a), 46) != 46]
            assert list(np.flatnonzero(info["action_mask"])) == (ok if obs < 45 else [])
        if terminated:
            ended["success" if obs == 45 else "failure"] += 1
            obs, info = env.reset()
    # Random afforded actions finish the task now and then; random actions fail.
    assert ended["success"] > 0 if masked else ended["failure"] > 100


def test_the_step_cap_truncates():
    env = gymnasium.make("irlab/TableCleaning-v0", max_episode_steps=3)
    env.reset()
    results = [env.step(a)[2:4] for a in (5, 4, 5)]  # go left, go home, go left: no failure
    assert results == [(False, False), (False, False), (False, True)]
    default = gymnasium.make("irlab/TableCleaning-v0")
    assert default.spec.max_episode_steps == 10_000


def test_info_says_the_state_in_words():
    env = irlab.gym.TableCleaningEnv()
    _, info = env.reset()
    assert info["variables"] == {"left_side": "dirty", "right_side": "dirty", "cup": "left", "hand": "home", "held": "free"}
    _, _, terminated, _, info = env.step(1)  # get cup at home: fails
    assert terminated and info["description"].startswith("failed state") and info["variables"] == {}
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    # The paper's 15-action episode succeeds with reward 1 - 14 × 0.01.
    env.reset()
    total = 0.0
    for a in [0, 6, 7, 4, 2, 5, 1, 6, 3, 4, 0, 5, 7, 4, 2]:
        obs, reward, terminated, truncated, info = env.step(a)
        total += reward
    assert obs == 45 and terminated and not truncated
    assert abs(total - 0.86) < 1e-9
    assert "final" in info["description"]


def test_a_state_with_no_afforded_action_truncates():
    _, _, oracle = irlab.gym.tables("oracle")
    masks = oracle[:45].copy()
    masks[1] = 0  # holding the sponge at home: nothing afforded
    single = irlab.gym.TableCleaningEnv(affordances=masks)
    vector = irlab.gym.TableCleaningVector(2, affordances=masks)
    single.reset()
    vector.reset()
    obs, reward, terminated, truncated, info = single.step(0)  # get sponge → state 1
    assert (obs, terminated, truncated) == (1, False, True)
    assert not info["action_mask"].any()
    obs, reward, terminated, truncated, info = vector.step(np.array([0, 5]))
    assert list(obs) == [1, 2] and list(terminated) == [False, False] and list(truncated) == [True, False]
    obs, *_ = vector.step(np.array([3, 4]))  # the truncated one is reset, the other steps
    assert list(obs) == [0, 0]
    with pytest.raises(ValueError, match="shape"):
        irlab.gym.TableCleaningEnv(affordances=np.ones((3, 8)))


@pytest.mark.parametrize("affordances", [None, "oracle"])
def test_vector_env_equals_sync_vector_env_over_the_single_env(affordances):
    n = 64
    ours = irlab.gym.TableCleaningVector(n, affordances=affordances, max_episode_steps=40)
    theirs = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make("irlab/TableCleaning-v0", affordances=affordances, max_episode_steps=40)] * n
    )
    assert ours.metadata["autoreset_mode"] == theirs.metadata["autoreset_mode"]
    o1, i1 = ours.reset(seed=3)
    o2, i2 = theirs.reset(seed=3)
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(3)
    for _ in range(2_000):
        if affordances:
            mask = i1["action_mask"]
            assert np.array_equal(mask, i2["action_mask"])
            actions = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in mask])
        else:
            actions = rng.integers(8, size=n)
        s1, s2 = ours.step(actions), theirs.step(actions)
        o1, r1, te1, tr1, i1 = s1
        o2, r2, te2, tr2, i2 = s2
        assert np.array_equal(o1, o2)
        assert np.array_equal(r1, r2)
        assert np.array_equal(te1, te2)
        assert np.array_equal(tr1, tr2)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space


def test_vector_env_refuses_bad_actions():
    env = irlab.gym.TableCleaningVector(4)
    env.reset()
    with pytest.raises(ValueError, match="actions\\[2\\] = 9"):
        env.step(np.array([0, 0, 9, 0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.int64))
