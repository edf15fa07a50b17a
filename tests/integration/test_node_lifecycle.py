"""Each node refuses an invalid parameter at start with a clear message and stops cleanly."""
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ros

NODES = {"simulator": "wpmec_sim.simulator_node",
         "device_scheduler": "wpmec_scheduler.device_scheduler_node",
         "policy": "wpmec_scheduler.policy_node"}


@pytest.mark.parametrize("name", NODES)
@pytest.mark.parametrize("param, words", [
    ("world.num_devices:=0", ["world.num_devices", "Min: 1"]),
    ("device.harvest_efficiency:=1.5", ["device.harvest_efficiency"]),
    ("scheduling.tau_rule:=fastest", ["scheduling.tau_rule", "exact"]),
])
def test_invalid_parameter_stops_the_node(name, param, words, ros_domain):
    res = subprocess.run([sys.executable, "-m", NODES[name], "--ros-args", "-p", param],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    text = res.stdout + res.stderr
    assert "invalid parameter" in text and "Traceback" not in text, text
    for w in words:
        assert w in text, text


@pytest.mark.parametrize("name", NODES)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signal(name, sig, ros_domain):
    p = subprocess.Popen([sys.executable, "-m", NODES[name]], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(2.5)                   # imports, rclpy.init, node creation
        assert p.poll() is None
        p.send_signal(sig)
        out, _ = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    assert "Traceback" not in out, out
