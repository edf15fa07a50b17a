"""The action table, the greedy and random policies, and Algorithm 2's alternation loop."""
import numpy as np
import pytest

from wpmec_scheduler.actions import MOVE_OFFSETS, NUM_ACTIONS, decode_actions, encode_actions
from wpmec_scheduler.alternation import decide_slot, round_converged
from wpmec_scheduler.baselines.greedy import GreedyPolicy
from wpmec_scheduler.baselines.random_policy import RandomPolicy
from wpmec_sim.config import make_config
from wpmec_sim.env import WpmecEnv, fallback_device_schedule, loiter_decision
from wpmec_sim.physics import DeviceDecision, UavDecision


@pytest.fixture
def env():
    e = WpmecEnv(make_config(), 2)
    e.reset(seed=5)
    return e


def test_action_table_is_34_actions_of_model_md(env):
    assert NUM_ACTIONS == 34 and MOVE_OFFSETS.shape == (17, 2)
    lengths = np.linalg.norm(MOVE_OFFSETS, axis=1)
    np.testing.assert_allclose(sorted(lengths), [0.0] + [25.0] * 8 + [50.0] * 8)
    a = encode_actions(np.array([[1, 0, 1, 0]] * 2), np.array([[0, 3, 16, 9]] * 2))
    d = decode_actions(a, env.state)
    np.testing.assert_array_equal(d.beta, [[1, 0, 1, 0]] * 2)
    np.testing.assert_allclose(d.waypoint, env.state.uav_xy + MOVE_OFFSETS[[0, 3, 16, 9]])
    with pytest.raises(ValueError, match="actions"):
        decode_actions(np.full((2, 4), 34), env.state)


def test_greedy_charges_below_25_percent_and_heads_for_its_devices(env):
    env.state.uav_energy[0, 0] = 0.2 * 400
    env.state.uav_energy[0, 1] = 0.3 * 400
    d = GreedyPolicy().act(env.state, fallback_device_schedule(env.state, None, env.config),
                           env.config)
    assert d.beta[0, 0] == 0 and d.beta[0, 1] == 1
    # The waypoint of UAV 0 in env 0 is the centroid of the devices nearest to it.
    s = env.state
    near = ((s.device_xy[0][:, None] - s.uav_xy[0][None]) ** 2).sum(-1).argmin(1) == 0
    if near.any():
        np.testing.assert_allclose(d.waypoint[0, 0], s.device_xy[0][near].mean(0))


def test_random_policy_is_seeded(env):
    dev = fallback_device_schedule(env.state, None, env.config)
    p, q = RandomPolicy(), RandomPolicy()
    p.reset(2, seed=3)
    q.reset(2, seed=3)
    a, b = p.act(env.state, dev, env.config), q.act(env.state, dev, env.config)
    np.testing.assert_array_equal(a.beta, b.beta)
    np.testing.assert_array_equal(a.waypoint, b.waypoint)


def test_convergence_thresholds(env):
    cfg = env.config
    u = loiter_decision(env.state)
    tau = np.array([0.4, 0.4])
    assert not round_converged(u, u, None, tau, cfg)            # round 1 never converges
    assert round_converged(u, u, tau, tau + 1e-4, cfg)
    assert not round_converged(u, u, tau, tau + 0.01, cfg)     # psi_tau = 1e-3
    moved = UavDecision(u.beta, u.waypoint + np.array([0.0, 2.0]))
    assert not round_converged(u, moved, tau, tau, cfg)        # psi_waypoint = 1 m
    flipped = UavDecision(1 - u.beta, u.waypoint)
    assert not round_converged(u, flipped, tau, tau, cfg)      # psi_beta = 0


class _Recorder:
    """A policy that records what the alternation hands it and answers a fixed decision."""
    name = "recorder"

    def __init__(self, answers):
        self.answers, self.calls = answers, []

    def reset(self, num_envs, seed=None):
        pass

    def act(self, state, devices, cfg, round_index):
        self.calls.append((round_index, devices.tau.copy()))
        return self.answers[min(round_index, len(self.answers)) - 1]


def test_alternation_rounds_and_round_limit(env):
    cfg = env.config
    base = loiter_decision(env.state)
    # Answers that keep changing: the loop stops at max_rounds = 3.
    changing = [UavDecision(base.beta, base.waypoint + k * 10.0) for k in range(1, 5)]
    seen = []

    def scheduler(state, plan, cfg):
        seen.append(plan.uav_xy.copy())
        return DeviceDecision(alpha=np.ones_like(state.device_energy, np.int8),
                              tau=np.full(state.num_envs, 0.5))

    rec = _Recorder(changing)
    d = decide_slot(env.state, rec, scheduler, cfg)
    assert d.rounds == 3 and [c[0] for c in rec.calls] == [1, 2, 3]
    # Round 1 schedules against slot t-1's decision (loiter), round i against round i-1's.
    np.testing.assert_allclose(seen[0], env.state.uav_xy)
    assert d.uav is changing[2]
    # Stable answers converge at round 2.
    rec = _Recorder([base])
    assert decide_slot(env.state, rec, scheduler, cfg).rounds == 2
