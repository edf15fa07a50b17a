"""Model directories (distral/model_io.py): save/load, and every refusal in one clear line."""
import json
import os
import pickle
import shutil
from pathlib import Path

import pytest
import torch

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.distral.agent import DistralAgent
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.model_io import ModelError, load_model, save_model
from wpmec_sim.config import ConfigError, make_config, to_dict

HP = DistralConfig(hidden=8, layers=1)


@pytest.fixture
def model_dir(tmp_path):
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2}})
    torch.manual_seed(0)
    d = tmp_path / "m"
    save_model(d, DistralAgent(2, HP), {"config": to_dict(cfg), "hyperparameters": to_dict(HP)})
    return d


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_round_trip(model_dir):
    agent, hp, card = load_model(model_dir)
    assert hp == HP and agent.num_uavs == 2 and card["format"] == "wpmec-model/1"
    torch.manual_seed(0)
    fresh = DistralAgent(2, HP)
    for a, b in zip(agent.state_dict().values(), fresh.state_dict().values()):
        assert torch.equal(a, b)


def test_refuses_a_directory_without_card(model_dir, tmp_path):
    (model_dir / "card.json").unlink()
    with pytest.raises(ModelError) as exc:
        load_model(model_dir)
    assert "no card.json" in one_line(exc)
    with pytest.raises(ModelError, match="no such model directory"):
        load_model(tmp_path / "nowhere")


@pytest.mark.parametrize("edit, words", [
    (lambda c: c.update(format="someone-else/3"), "not a wpmec model card"),
    (lambda c: c.update(algorithm="dqn"), "algorithm 'dqn'"),
    (lambda c: c.update(observation="absolute-grid/9"), "observation encoding"),
    (lambda c: c["hyperparameters"].update(mu=-1), "bad hyperparameters"),
    (lambda c: c["config"]["world"].update(num_uavs=0), "bad scenario configuration"),
])
def test_refuses_foreign_or_broken_cards(model_dir, edit, words):
    card = json.loads((model_dir / "card.json").read_text())
    edit(card)
    (model_dir / "card.json").write_text(json.dumps(card))
    with pytest.raises(ModelError) as exc:
        load_model(model_dir)
    assert words in one_line(exc)


def test_refuses_a_card_that_is_not_json(model_dir):
    (model_dir / "card.json").write_text("{not json")
    with pytest.raises(ModelError, match="not a readable JSON model card"):
        load_model(model_dir)


def test_refuses_corrupt_and_truncated_weights(model_dir):
    w = model_dir / "weights.pt"
    data = w.read_bytes()
    w.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelError) as exc:
        load_model(model_dir)
    assert "corrupt or truncated" in one_line(exc)
    w.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(ModelError, match="weights"):
        load_model(model_dir)
    w.unlink()
    with pytest.raises(ModelError, match="missing weights file"):
        load_model(model_dir)


class _Payload:
    """Unpickling this would create the marker file: code a weights file must never run."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_refuses_a_pickle_that_carries_code_without_running_it(model_dir, tmp_path, how):
    marker = tmp_path / "pwned"
    evil = {"q.net.0.weight": _Payload(marker)}
    w = model_dir / "weights.pt"
    if how == "torch.save":
        torch.save(evil, w)
    else:
        w.write_bytes(pickle.dumps(evil))
    with pytest.raises(ModelError) as exc:
        load_model(model_dir)
    msg = one_line(exc)
    assert "refused" in msg and "may carry code" in msg
    assert not marker.exists()


class _ExecPayload:
    """Unpickling this would run Python source (builtins.exec): it sets a flag in os.environ."""

    def __reduce__(self):
        return (exec, ("import os; os.environ['WPMEC_PWNED'] = '1'",))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("how", ["exec in a raw pickle", "exec beside real tensors",
                                 "touch beside real tensors", "through make_algorithm"])
def test_code_hidden_in_weights_never_runs(model_dir, tmp_path, monkeypatch, how):
    """Other payloads and places: an exec payload, code among the real tensors of the model
    (one extra entry in a real state_dict), and the path the policy node takes (make_algorithm;
    the node turns the ModelError into exit code 2 with this message)."""
    monkeypatch.delenv("WPMEC_PWNED", raising=False)
    marker = tmp_path / "pwned"
    w = model_dir / "weights.pt"
    real = dict(torch.load(w, weights_only=True))
    if how == "exec in a raw pickle":
        w.write_bytes(pickle.dumps({"q.net.0.weight": _ExecPayload()}))
    elif how == "exec beside real tensors":
        torch.save({**real, "zz": _ExecPayload()}, w)
    else:
        torch.save({**real, "q.net.0.bias": _Payload(marker)}, w)
    with pytest.raises(ModelError) as exc:
        if how == "through make_algorithm":
            make_algorithm("mural", make_config({"world": {"num_devices": 6, "num_uavs": 2}}),
                           model_dir)
        else:
            load_model(model_dir)
    msg = one_line(exc)
    assert "refused" in msg and "may carry code" in msg and str(w) in msg
    assert not marker.exists() and "WPMEC_PWNED" not in os.environ


def test_refuses_weights_that_are_not_a_state_dict(model_dir):
    torch.save([torch.zeros(3)], model_dir / "weights.pt")
    with pytest.raises(ModelError, match="not a state_dict"):
        load_model(model_dir)


def test_refuses_another_u_and_other_shapes(model_dir):
    with pytest.raises(ModelError) as exc:
        load_model(model_dir, make_config({"world": {"num_uavs": 6}}))
    assert "trained for U = 2" in one_line(exc) and "U = 6" in one_line(exc)
    torch.save(DistralAgent(2, DistralConfig(hidden=12, layers=1)).state_dict(),
               model_dir / "weights.pt")
    with pytest.raises(ModelError) as exc:
        load_model(model_dir)
    assert "do not fit" in one_line(exc)
    torch.save(DistralAgent(3, HP).state_dict(), model_dir / "weights.pt")  # weights for U = 3
    with pytest.raises(ModelError, match="do not fit"):
        load_model(model_dir)


def test_model_error_is_a_value_and_config_error():
    assert issubclass(ModelError, ValueError) and issubclass(ModelError, ConfigError)


@pytest.mark.parametrize("name, side", [("mural", "mural"), ("nsd", "nsd"), ("oo", "oo")])
def test_registry_loads_the_model_with_its_device_side(model_dir, name, side):
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2}})
    policy, scheduler = make_algorithm(name, cfg, model_dir)
    assert policy.name == name and policy.mode == "greedy" and scheduler.kind == side
    with pytest.raises(ModelError, match="trained for U = 2"):
        make_algorithm(name, make_config({"world": {"num_uavs": 3}}), model_dir)


def test_copied_model_directory_still_loads(model_dir, tmp_path):
    shutil.copytree(model_dir, tmp_path / "copy")
    load_model(tmp_path / "copy")
