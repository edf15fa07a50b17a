"""The one-environment fast paths (physics.SINGLE_FAST_PATH, device_scheduling.SINGLE_FAST_PATH)
give bit for bit what the batched numpy code gives: records, states and decisions compared by
repr (signed zeros and dtypes included) over random slots."""
from dataclasses import fields

import numpy as np
import pytest

from wpmec_scheduler import device_scheduling as ds
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_sim import physics
from wpmec_sim.config import DeviceConfig, make_config
from wpmec_sim.env import WpmecEnv, loiter_decision

pytestmark = pytest.mark.filterwarnings("error")


@pytest.fixture
def paths(monkeypatch):
    def use(fast: bool):
        monkeypatch.setattr(physics, "SINGLE_FAST_PATH", fast)
        monkeypatch.setattr(ds, "SINGLE_FAST_PATH", fast)
    yield use


def _as_text(obj) -> str:
    out = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out.append((f.name, str(v.dtype), v.shape, repr(v.tolist())))
        else:
            out.append((f.name, repr(v)))
    return repr(out)


def _trajectory(m, u, side, mode, seed, slots=60):
    cfg = make_config({"world": {"num_devices": m, "num_uavs": u}})
    env = WpmecEnv(cfg, 1, device_scheduler=make_device_scheduler(side))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(slots):
        d = loiter_decision(env.state)
        if mode == "random":
            d.beta[:] = rng.integers(0, 2, d.beta.shape)
            d.waypoint[:] = rng.uniform(-50.0, 1100.0, d.waypoint.shape)
        elif mode == "serve":
            d.beta[:] = 1
        env.step(d)
        out += [_as_text(env.last_record), _as_text(env.state), _as_text(env.last_devices)]
    return out


@pytest.mark.parametrize("m,u", [(40, 4), (100, 8), (7, 1), (130, 9)])
@pytest.mark.parametrize("side", ["mural", "oo", "fallback", "nsd"])
@pytest.mark.parametrize("mode", ["random", "serve", "loiter"])
def test_env_single_fast_path_equals_batched_code(paths, m, u, side, mode):
    paths(False)
    reference = _trajectory(m, u, side, mode, seed=m + u)
    paths(True)
    assert _trajectory(m, u, side, mode, seed=m + u) == reference


def test_scheduler_single_fast_path_equals_batched_code(paths):
    dev = DeviceConfig()
    rng = np.random.default_rng(7)
    for trial in range(400):
        m = int(rng.integers(1, 60))
        # many zeros, signed zeros, devices at their limits, starved and infeasible slots
        E = rng.choice([0.0, -0.0, 0.1125, 0.0125, 0.3], m) * rng.choice([1.0, rng.random()])
        E = np.where(rng.random(m) < 0.5, rng.uniform(0, 0.5, m), E)
        ph = np.where(rng.random(m) < 0.3, rng.choice([0.0, -0.0], m), rng.uniform(0, 0.5, m))
        has = rng.random(m) < 0.8
        R = np.where(has, rng.uniform(0, 2e7, m), 0.0)
        P = np.where(has, 0.1, rng.choice([0.0, -0.0], m))
        uav = np.array([rng.uniform(1e-3, 30.0)])
        kw = dict(objective=str(rng.choice(["efficiency", "bits"])),
                  local=bool(rng.random() < 0.7),
                  tau_rule=str(rng.choice(["exact", "theorem3"])))
        if kw["objective"] == "bits":
            kw["alpha"] = (rng.random((1, m)) < 0.5).astype(np.int8)
        args = (E[None], ph[None], R[None], P[None], uav, dev, float(rng.choice([1.0, 0.5])))
        paths(False)
        reference = _as_text(ds.schedule_devices(*args, **kw))
        paths(True)
        assert _as_text(ds.schedule_devices(*args, **kw)) == reference, (trial, kw)


def test_sum_like_numpy_rounds_as_numpy():
    rng = np.random.default_rng(3)
    for n in list(range(1, 300)) * 3:
        x = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 6, n)
        x[rng.random(n) < 0.3] = rng.choice([0.0, -0.0])
        if rng.random() < 0.1:
            x[:] = -0.0
        assert repr(physics._sum_like_numpy(x.tolist())) == repr(float(np.add.reduce(x[None],
                                                                                      axis=-1)[0]))
