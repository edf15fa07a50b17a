"""The /diagnostics and /wpmec/run codecs (wpmec_msgs_py.health): what a node reports is what the
simulator reads back into summary.json."""
from rclpy.serialization import deserialize_message, serialize_message

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from wpmec_msgs_py.health import (RunInfo, health_array, health_from_status, health_to_status,
                                  run_from_msg, run_to_msg)


def wire(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_counters_round_trip_through_a_diagnostic_array():
    counters = {"published": {"/wpmec/decision/uavs": 40},
                "dropped": {"/wpmec/state": {"header.frame_id:frame": 3, "stale_slot": 1}},
                "restarts": 1, "latency_s": {"count": 60, "mean": 0.0072, "max": 0.039},
                "run_id": "5fae661247bff71c", "ended_run": "5fae661247bff71c"}
    status = health_to_status("policy", counters, "run ended")
    assert status.level == DiagnosticStatus.WARN      # it dropped messages
    [back] = wire(health_array(status)).status
    assert back.name == "policy" and back.hardware_id == "wpmec"
    assert health_from_status(back) == {"message": "run ended", **counters}
    keys = [kv.key for kv in back.values]
    assert "dropped:/wpmec/state:header.frame_id:frame" in keys   # readable with ros2 topic echo
    clean = health_to_status("device_scheduler", {"published": {}, "dropped": {}}, "running")
    assert clean.level == DiagnosticStatus.OK
    assert health_from_status(clean) == {"message": "running", "published": {}, "dropped": {}}
    assert isinstance(wire(health_array(clean)), DiagnosticArray)


def test_run_ids_come_back_as_text_whatever_their_digits():
    # 16 hex digits can be all decimal digits, or digits around one 'e' (a float's syntax)
    for rid in ("1234567890123456", "12e4567890123456", "5fae661247bff71c"):
        counters = {"published": {}, "dropped": {}, "run_id": rid, "ended_run": rid,
                    "matched_run": rid, "restarts": 2}
        back = health_from_status(wire(health_array(health_to_status("p", counters, "x"))
                                       ).status[0])
        assert back == {"message": "x", **counters}, back


def test_run_announcements():
    run = RunInfo(run_id="00ff00ff00ff00ff", seed=5, slots=300)
    assert run_from_msg(wire(run_to_msg(run))) == run and not run.ended
    ended = RunInfo(run_id=run.run_id, state="ended", seed=5, slots=300, resumed=True,
                    last_slot=299)
    assert run_from_msg(wire(run_to_msg(ended))) == ended and ended.ended
    assert run_from_msg(DiagnosticStatus(name="something else")) is None
    assert run_from_msg(DiagnosticStatus(name="wpmec run")) is None     # no run_id
