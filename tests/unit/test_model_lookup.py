"""Which committed model a scenario runs (wpmec_scheduler/models.py): the model trained at its
sweep point when there is one whose card says so, else the one for its U."""
import json

import pytest

from wpmec_scheduler import models
from wpmec_sim.config import make_config


def _model(root, name, **world):
    """A model directory with only the card fields the lookup reads."""
    d = root / name
    d.mkdir()
    base = {"num_devices": 40, "num_uavs": 4, "num_aps": 4, "seed": 0}
    (d / "card.json").write_text(json.dumps({"config": {"world": {**base, **world}}}))
    return d


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.setattr(models, "REPO_MODELS", tmp_path)
    return tmp_path


@pytest.mark.parametrize("world, name", [
    ({}, "mural-default"),
    ({"num_devices": 60}, "mural-m60"),
    ({"num_aps": 7}, "mural-ap7"),
    ({"num_uavs": 5}, "mural-u5"),
    ({"num_devices": 60, "num_uavs": 8, "num_aps": 9}, "mural-m60-u8-ap9"),
])
def test_point_model_name_carries_what_differs_from_the_default(world, name):
    cfg = make_config().replace(**{f"world.{k}": v for k, v in world.items()})
    assert models.point_model_name(cfg) == name


def test_a_point_model_is_preferred_where_its_card_matches(root):
    default = _model(root, "mural-default")
    m60 = _model(root, "mural-m60", num_devices=60)
    u8 = _model(root, "mural-u8", num_uavs=8)
    cfg = make_config()
    assert models.default_model_dir(cfg) == default
    assert models.default_model_dir(cfg.replace(**{"world.num_devices": 60})) == m60
    # no model trained at this point: the one for its U
    assert models.default_model_dir(cfg.replace(**{"world.num_devices": 80})) == default
    assert models.default_model_dir(cfg.replace(**{"world.num_aps": 7})) == default
    assert models.default_model_dir(cfg.replace(**{"world.num_devices": 60,
                                                   "world.num_uavs": 8})) == u8
    # another algorithm's models are not consulted
    assert models.default_model_dir(cfg.replace(**{"world.num_devices": 60}), "team") \
        == root / "team-u4"


def test_a_point_model_whose_card_disagrees_is_not_taken(root):
    default = _model(root, "mural-default")
    _model(root, "mural-m60", num_devices=80)       # misnamed: trained at M = 80
    (root / "mural-ap7").mkdir()                     # no card
    cfg = make_config()
    assert models.default_model_dir(cfg.replace(**{"world.num_devices": 60})) == default
    assert models.default_model_dir(cfg.replace(**{"world.num_aps": 7})) == default


@pytest.mark.parametrize("world, name", [({"num_aps": 7}, "mural-ap7"),
                                         ({"num_devices": 60}, "mural-m60")])
def test_the_committed_point_model_is_what_a_run_loads(world, name):
    """The committed models: a run at a sweep point loads that point's weights and says so."""
    pytest.importorskip("torch")
    from wpmec_scheduler.algorithms import make_policy
    cfg = make_config().replace(**{f"world.{k}": v for k, v in world.items()})
    policy = make_policy("mural", cfg)
    assert policy.model_dir == str(models.REPO_MODELS / name)
