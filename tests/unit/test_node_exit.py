"""How a node process ends on SIGINT/SIGTERM (node_main.StopRequest): in order when it can, and
within EXIT_GRACE_S when the main loop or the middleware's teardown hangs (no SIGKILL needed)."""
import signal
import subprocess
import sys
import time

from wpmec_sim.node_main import EXIT_BACKSTOP_S, EXIT_GRACE_S

SCRIPT = r"""
import sys, time
from wpmec_sim.node_main import StopRequest
stop = StopRequest("probe")
print("ready", flush=True)
mode = sys.argv[1]
if mode == "orderly":
    stop.requested.wait(30)
    stop.left_loop()
    time.sleep(EXIT_AFTER)        # an at_exit that takes longer than the grace: not timed
    stop.exit_code = 0
    stop.teardown()
    print("done", flush=True)
elif mode == "stuck_loop":
    time.sleep(60)                # the main loop never looks at the request
elif mode == "stuck_teardown":
    stop.requested.wait(30)
    stop.left_loop()
    stop.exit_code = 0            # the node's work is done
    stop.teardown()
    time.sleep(60)                # the middleware's teardown hangs
elif mode == "stuck_teardown_in_c":
    import ctypes
    stop.requested.wait(30)
    stop.left_loop()
    stop.exit_code = 0
    stop.teardown()
    ctypes.PyDLL(None).sleep(60)  # hangs in C holding the GIL, as rclpy's destroy calls do
""".replace("EXIT_AFTER", str(EXIT_GRACE_S + 1))


def run(mode, sig=signal.SIGINT):
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, mode], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        t0 = time.monotonic()
        p.send_signal(sig)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, time.monotonic() - t0, out, err


def test_orderly_exit_is_not_cut_short():
    # (SIGTERM and SIGINT through real nodes: tests/integration/test_node_lifecycle.py)
    code, took, out, err = run("orderly")
    assert code == 0 and "done" in out and err == "", (code, err)
    assert took > EXIT_GRACE_S + 1      # what the node does at exit is not timed


def test_a_main_loop_that_never_stops_ends_with_1():
    code, took, _, err = run("stuck_loop")
    assert code == 1, err
    assert "the main loop did not stop" in err
    assert EXIT_GRACE_S <= took < EXIT_GRACE_S + 5


def test_a_hung_teardown_after_the_work_ends_with_0():
    code, took, _, err = run("stuck_teardown", signal.SIGTERM)
    assert code == 0, err
    assert "the middleware teardown did not finish" in err
    assert EXIT_GRACE_S <= took < EXIT_GRACE_S + 5


def test_a_teardown_hung_in_c_with_the_gil_ends_with_0():
    # the Python timer cannot run; the kernel timer ends the process with the same code
    code, took, _, err = run("stuck_teardown_in_c", signal.SIGTERM)
    assert code == 0, err
    assert EXIT_GRACE_S + EXIT_BACKSTOP_S <= took < EXIT_GRACE_S + EXIT_BACKSTOP_S + 5


def test_exit_timer_ends_the_process_with_its_code_unless_cancelled():
    script = ("import time; from wpmec_sim.node_main import ExitTimer\n"
              "kept = ExitTimer(0.2, 0); kept.cancel(); time.sleep(0.5)\n"
              "print('alive', flush=True)\n"
              "fired = ExitTimer(0.2, 7); assert fired.armed; time.sleep(30)\n")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=20)
    assert p.returncode == 7 and p.stdout == "alive\n", (p.returncode, p.stdout, p.stderr)


def test_counting_publisher_and_the_exit_report(capsys):
    from collections import Counter
    from types import SimpleNamespace as NS

    from wpmec_msgs_py.contract import InputGuard
    from wpmec_sim.node_main import CountingPublisher, report_exit

    sent = []
    counts = Counter()
    p = CountingPublisher(NS(topic_name="/a", publish=sent.append, depth=7), counts)
    CountingPublisher(NS(topic_name="/b", publish=sent.append), counts)
    assert counts == {"/a": 0, "/b": 0} and list(counts) == ["/a", "/b"]   # listed at 0
    p.publish("m1")
    p.publish("m2")
    assert sent == ["m1", "m2"] and counts["/a"] == 2 and p.depth == 7     # the rest passes
    guard = InputGuard()
    guard.count("/c", "stale_slot")
    report_exit(NS(get_name=lambda: "probe", guard=guard, published=counts))
    report_exit(NS(get_name=lambda: "quiet", guard=None, published=Counter()))
    assert capsys.readouterr().out.splitlines() == [
        "[probe] dropped messages: 1 {'/c': {'stale_slot': 1}}",
        "[probe] published 2 messages on /a", "[probe] published 0 messages on /b"]
