"""Simulator checkpoints: a resumed world is the same world; a bad checkpoint is refused."""
import json

import numpy as np
import pytest

from wpmec_sim.checkpoint import (CheckpointError, CheckpointWriter, iter_slot_journal,
                                  journal_path, load_checkpoint, read_slot_journal,
                                  remove_checkpoint)
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS, summarize
from wpmec_sim.slot_coordinator import SlotCoordinator

CFG = make_config(overrides=["world.num_devices=12", "world.num_uavs=3"])


def run_slots(core, n, writer=None):
    """n slots with no decisions arriving (the fallback), as a simulator would run them."""
    out = []
    for _ in range(n):
        core.begin_slot()
        o = core.finish()
        out.append({k: v for k, v in o.metrics.items() if k not in WALL_TIME_KEYS})
        if writer is not None:
            writer.save(core.state, core.rngs, core.deadline_misses, o.metrics)
    return out


def test_resumed_world_continues_bit_for_bit(tmp_path):
    path = tmp_path / "ck.npz"
    straight = run_slots(SlotCoordinator(CFG, 5), 12)

    first = SlotCoordinator(CFG, 5)
    w = CheckpointWriter(path, CFG)
    run_slots(first, 7, w)
    w.close()
    cp = load_checkpoint(path, CFG)
    assert cp.state.slot == 7 and cp.deadline_misses == 7 and len(cp.slot_metrics) == 7
    resumed = SlotCoordinator(CFG, 5)
    resumed.resume(cp.state, cp.rngs, cp.deadline_misses)
    rest = run_slots(resumed, 5)
    before = [{k: v for k, v in m.items() if k not in WALL_TIME_KEYS} for m in cp.slot_metrics]
    assert before + rest == straight
    # the RNG draws the same future: device moves depend on it
    np.testing.assert_array_equal(resumed.state.device_xy, state_after(12).device_xy)


def state_after(n):
    core = SlotCoordinator(CFG, 5)
    run_slots(core, n)
    return core.state


def test_journal_lines_past_the_checkpoint_are_cut(tmp_path):
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG)
    run_slots(SlotCoordinator(CFG, 1), 3, w)
    w.close()
    with journal_path(path).open("a") as f:   # a crash between the append and the rename
        f.write(json.dumps({"slot": 3}) + "\n" + '{"slot": 4, "trunc')
    cp = load_checkpoint(path, CFG)
    assert [m["slot"] for m in cp.slot_metrics] == [0, 1, 2]
    assert len(journal_path(path).read_text().splitlines()) == 3


def test_no_checkpoint_is_a_new_world(tmp_path):
    assert load_checkpoint(tmp_path / "none.npz", CFG) is None
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG)
    run_slots(SlotCoordinator(CFG, 1), 1, w)
    w.close()
    remove_checkpoint(path)
    assert not path.exists() and not journal_path(path).exists()


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_damaged_checkpoint_refused_naming_the_file(tmp_path, damage):
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG)
    run_slots(SlotCoordinator(CFG, 1), 2, w)
    w.close()
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"\x00garbage" * 50,
                      "empty": b""}[damage])
    with pytest.raises(CheckpointError, match="ck.npz.*(damaged|delete)"):
        load_checkpoint(path, CFG)


def test_checkpoint_of_another_scenario_refused(tmp_path):
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG)
    run_slots(SlotCoordinator(CFG, 1), 2, w)
    w.close()
    other = make_config(overrides=["world.num_devices=13", "world.num_uavs=3"])
    with pytest.raises(CheckpointError, match="another scenario"):
        load_checkpoint(path, other)


def test_pickled_content_is_not_loaded(tmp_path):
    """An object array in the file (a pickle) is refused, not unpickled."""
    path = tmp_path / "ck.npz"
    marker = tmp_path / "executed"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))
    np.savez(path, meta=np.array([Payload()], dtype=object))
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(path, CFG)
    assert not marker.exists()


def test_short_journal_refused(tmp_path):
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG)
    run_slots(SlotCoordinator(CFG, 1), 3, w)
    w.close()
    journal_path(path).write_text("{}\n")
    with pytest.raises(CheckpointError, match="1 of 3 slots"):
        load_checkpoint(path, CFG)


def test_journal_streams_the_run_and_its_summary(tmp_path):
    """The simulator's summary of a checkpointed run reads the journal one slot at a time: the
    lines are the slots' metrics in order, and summarize over that stream equals summarize over
    the list (the summary of a long run does not hold the run in memory)."""
    path = tmp_path / "ck.npz"
    core, w = SlotCoordinator(CFG, 2), CheckpointWriter(path, CFG)
    for _ in range(9):
        core.begin_slot()
        w.save(core.state, core.rngs, core.deadline_misses, core.finish().metrics)
    w.close()
    lines = iter_slot_journal(path)
    assert not isinstance(lines, list)
    slots = [json.loads(line) for line in lines]
    assert [s["slot"] for s in slots] == list(range(9)) and slots == read_slot_journal(path)
    streamed = summarize(json.loads(line) for line in iter_slot_journal(path))
    assert streamed == summarize(slots) and streamed["slots"] == 9
    assert streamed["missed_total"] == 9    # no decisions came: every slot fell back
    assert list(iter_slot_journal(tmp_path / "none.npz")) == []


def test_the_run_id_is_kept_in_the_checkpoint(tmp_path):
    """A resumed simulator keeps its world's identity (/wpmec/run), so that the decision nodes
    do not start over; a checkpoint written before run ids resumes with none (a new id)."""
    path = tmp_path / "ck.npz"
    w = CheckpointWriter(path, CFG, run_id="5fae661247bff71c")
    run_slots(SlotCoordinator(CFG, 5), 3, w)
    w.close()
    assert load_checkpoint(path, CFG).run_id == "5fae661247bff71c"
    w = CheckpointWriter(tmp_path / "old.npz", CFG)
    run_slots(SlotCoordinator(CFG, 5), 1, w)
    w.close()
    assert load_checkpoint(tmp_path / "old.npz", CFG).run_id == ""
