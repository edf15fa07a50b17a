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
def test_clean_shutdown_on_signal(name, sig, ros_domain, tmp_path):
    log = tmp_path / "node.log"
    p = subprocess.Popen([sys.executable, "-m", NODES[name]], stdout=log.open("w"),
                         stderr=subprocess.STDOUT, text=True)
    try:
        # Signal once the node has started (it logs its configuration), not during imports.
        end = time.monotonic() + 60
        while f"[{name}]: {name}:" not in log.read_text() and time.monotonic() < end:
            assert p.poll() is None, log.read_text()
            time.sleep(0.1)
        p.send_signal(sig)
        p.wait(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    out = log.read_text()
    assert p.returncode == 0, out
    assert "Traceback" not in out, out
