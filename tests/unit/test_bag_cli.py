"""`wpmec bag` without a ROS graph: slot of each message, re-simulating a slot, the player's
selection, option parsing. (The live parts are in tests/integration/test_recording.py.)"""
import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.tables import slot_to_stamp
from wpmec_msgs_py.viz import scene_markers, uav_path
from wpmec_bringup import bag as bag_tools
from wpmec_bringup.cli import bag as bag_command
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.alternation import decide_slot
from wpmec_bringup.cli import build_parser
from wpmec_sim.bag import BagError, BagWriter, message_slot, open_bag
from wpmec_sim.config import make_config, to_dict
from wpmec_sim.messages import devices_to_msg, metrics_to_msg, state_to_msg, uav_to_msg
from wpmec_sim.metrics import slot_metrics
from wpmec_sim.physics import apply_slot, initial_state, plan_slot
from rosgraph_msgs.msg import Clock

CFG = make_config(overrides=["world.num_devices=12", "world.num_uavs=3", "world.seed=2",
                             "world.slot_length=0.5"])


def play_slots(n=6, algorithm="greedy"):
    """n slots of the physics core: (state msg, uav msg, device msg, metrics) per slot."""
    policy, side = make_algorithm(algorithm, CFG)
    policy.reset(1, CFG.world.seed)
    state, rngs = initial_state(CFG, [CFG.world.seed])
    out = []
    for _ in range(n):
        d = decide_slot(state, policy, side, CFG)
        msg = state_to_msg(state, CFG)
        plan = plan_slot(state, d.uav, CFG)
        nxt, rec = apply_slot(state, plan, d.devices, CFG, rngs)
        out.append((msg, uav_to_msg(d.uav, state.slot, d.rounds, True, CFG),
                    devices_to_msg(d.devices, state.slot, d.rounds, d.rounds >= 3),
                    slot_metrics(rec, CFG.world.slot_length, rounds=d.rounds)))
        state = nxt
    return out


def test_resimulating_a_slot_from_its_state_message_is_exact():
    for state, uav, dev, metrics in play_slots():
        got, fallback = bag_tools.resimulate(CFG, state, uav, dev)
        assert not fallback
        for k in ("efficiency", "bits", "energy", "tau", "harvested_devices", "uav_violations"):
            assert got[k] == metrics[k], k
    got, fallback = bag_tools.resimulate(CFG, state, None, None)   # the simulator's fallback
    assert fallback and got["tau"] == 0.5


def write_bag(path, slots):
    T_ = CFG.world.slot_length
    with BagWriter(path, custom_data={"scenario": yaml.safe_dump(to_dict(CFG)),
                                      "algorithm": "greedy"}) as w:
        for t in (T.CLOCK, T.STATE, T.DEVICE_DECISION, T.UAV_DECISION, T.METRICS, T.MARKERS,
                  "/wpmec/path/uav_0"):
            w.add_topic(t, T.topic(t).type_name, [T.topic(t).offered_qos])
        now = 1_000_000_000
        for state, uav, dev, metrics in slots:
            s = state.slot
            stamp = slot_to_stamp(s, T_)
            m = dict(metrics, slot=s, sim_time=s * T_)
            for topic, msg in ((T.CLOCK, Clock(clock=stamp)), (T.STATE, state.to_msg(T_)),
                               (T.DEVICE_DECISION, dev.to_msg(T_)), (T.UAV_DECISION, uav.to_msg(T_)),
                               (T.METRICS, metrics_to_msg(m).to_msg()),
                               (T.MARKERS, scene_markers(stamp, device_xyz=state.device_xyz,
                                                         device_energy=state.devices["energy"],
                                                         device_capacity=0.5,
                                                         uav_xyz=state.uav_xyz,
                                                         uav_beta=state.uavs["beta"],
                                                         ap_xyz=np.zeros((1, 3)),
                                                         laser_xyz=np.zeros(3))),
                               ("/wpmec/path/uav_0", uav_path(state.uav_xyz[:1], stamp))):
                w.write(topic, serialize_message(msg), now)
                now += 1_000
    return open_bag(path)


def test_message_slot_of_every_wpmec_type(tmp_path):
    bag = write_bag(tmp_path / "b", play_slots(4))
    seen = {}
    for m in bag.messages():
        seen.setdefault(m.topic, []).append(message_slot(m.type_name, m.data, 0.5))
    assert all(v == [0, 1, 2, 3] for v in seen.values()), seen
    assert message_slot("std_msgs/msg/String", b"\0\1\0\0", 1.0) is None
    assert message_slot("sensor_msgs/msg/PointCloud2", b"\0\1", 1.0) is None


def test_load_run_info_compare_and_player_selection(tmp_path):
    slots = play_slots(5)
    a = write_bag(tmp_path / "a", slots)
    run = bag_tools.load_run(a)
    assert run.slots == [0, 1, 2, 3, 4] and run.cfg == CFG and run.algorithm == "greedy"
    assert run.final(2)[0] == slots[2][1] and run.final(2)[1] == slots[2][2]
    rows, summary = bag_tools.compare_runs(run, run)
    assert summary["same_decisions"] == 5 and summary["resim_vs_recorded_a"] == 0.0

    # B: another algorithm's decisions, on A's states.
    other = [(s, u, d, m) for (s, _, _, m), (_, u, d, _) in zip(slots, play_slots(5, "random"))]
    b = write_bag(tmp_path / "b", other)
    rows, summary = bag_tools.compare_runs(run, bag_tools.load_run(b))
    assert summary["different_decisions"] > 0
    for r, (state, _, _, _), (_, u, d, _) in zip(rows, slots, other):   # B's decisions on A's states
        assert r.eta_b == bag_tools.resimulate(CFG, state, u, d)[0]["efficiency"]
    info = bag_tools.info_dict(tmp_path / "a")
    assert info["slots"] == 5 and info["scenario"]["num_devices"] == 12

    p = bag_tools.Player(a, bag_tools.PlayOptions(topics=[T.STATE], start_slot=1, end_slot=3))
    sel = list(p._selection())
    assert [(t, s) for t, _, _, s in sel] == [(T.CLOCK, 1), (T.STATE, 1), (T.CLOCK, 2),
                                              (T.STATE, 2), (T.CLOCK, 3), (T.STATE, 3)]
    p = bag_tools.Player(a, bag_tools.PlayOptions(topics=[T.STATE], clock=False))
    assert {t for t, *_ in p._selection()} == {T.STATE} and not p.synth_clock
    with pytest.raises(BagError, match="no topic"):
        bag_tools.Player(a, bag_tools.PlayOptions(topics=["/nope"]))


def test_option_parsing():
    assert bag_command._parse_remap(["/a:=/b"]) == {"/a": "/b"}
    assert bag_command._parse_wait(["3", "/wpmec/state=2"]) == {"*": 3, "/wpmec/state": 2}
    for bad in (["a:=/b"], ["/a=/b"]):
        with pytest.raises(ValueError):
            bag_command._parse_remap(bad)
    with pytest.raises(ValueError):
        bag_command._parse_wait(["x"])
    args = build_parser().parse_args(["run", "--no-record"])
    assert args.no_record
    args = build_parser().parse_args(["bag", "play", "b", "--rate", "0", "--remap", "/a:=/b",
                                      "--wait", "2", "--lockstep"])
    assert args.rate == 0 and args.lockstep and args.wait == ["2"]


def test_bag_info_and_help_import_neither_torch_nor_the_executors(tmp_path):
    """`wpmec --help` and `wpmec bag info` stay light: a fresh interpreter runs them and lists
    what they loaded (torch costs ~2 s to import; rclpy's executors bring the whole node
    stack)."""
    import json
    import subprocess
    import sys
    write_bag(tmp_path / "b", play_slots(3))
    probe = ("import json, sys\nfrom wpmec_bringup.cli import main\n"
             "try:\n    code = main(sys.argv[1:])\nexcept SystemExit as e:\n    code = e.code\n"
             "print(json.dumps({'code': code, 'modules': sorted(sys.modules)}))\n")
    for argv in (["--help"], ["bag", "info", str(tmp_path / "b")]):
        out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True,
                             text=True, timeout=60)
        got = json.loads(out.stdout.strip().splitlines()[-1])
        assert got["code"] == 0, out.stderr
        heavy = [m for m in got["modules"] if m == "torch" or m.startswith("torch.")
                 or m.startswith("rclpy.executors")]
        assert not heavy, (argv, heavy[:5])
    assert "slots        3 (0..2)" in out.stdout   # bag info did read the bag
