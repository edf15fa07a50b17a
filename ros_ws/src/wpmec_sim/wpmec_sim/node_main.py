"""The main() of every wpmec node: init, spin, report what was dropped and published, shut down.

SIGINT and SIGTERM are taken by ``StopRequest``, not by rclpy's handler: the main loop sees the
request within ``POLL_S`` and stops in order (the node's ``at_exit``, the exit
report, then the node and the context are destroyed). Two clocks bound a hang, so that a
container or a supervisor never has to SIGKILL a node that has done its work: a main loop that
does not notice the signal within ``EXIT_GRACE_S`` ends the process with 1, and a teardown (after
the report) that does not finish within ``EXIT_GRACE_S`` ends it with the exit code it would have
had. (Seen a few times in the test suite: Fast DDS 2.14 waiting in
``DomainParticipant::set_listener`` while rmw destroys the participant, for more than 10 s.)
"""
from __future__ import annotations

import os
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .config import ConfigError

POLL_S = 0.1          # how often the main loop looks at the stop request when idle
EXIT_GRACE_S = 5.0    # the longest the loop may take to notice a stop, or the teardown to finish
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """SIGINT/SIGTERM of this process. Python's handler sets ``requested`` (in the main thread,
    between two bytecodes: the main loop returns to Python every POLL_S); Python's C-level
    handler also writes the signal to a pipe (``signal.set_wakeup_fd``) that a thread of ours
    reads, so the signal is seen even while the main thread is stuck in C. Create it in the
    main thread, before rclpy.init."""

    def __init__(self, name: str):
        self.name = name
        self.requested = threading.Event()
        self.exit_code = 1          # what a forced exit returns; run_node sets it as it goes
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self._loop_left = False
        for sig in STOP_SIGNALS:
            signal.signal(sig, lambda *_: self.requested.set())
        read_end, write_end = os.pipe()
        os.set_blocking(write_end, False)
        signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
        threading.Thread(target=self._wait, args=(read_end,), name="stop-signals",
                         daemon=True).start()

    def _wait(self, read_end: int) -> None:
        while True:
            got = os.read(read_end, 64)
            if not any(b in got for b in (int(s) for s in STOP_SIGNALS)):
                continue
            self.requested.set()
            with self._lock:
                if not self._loop_left:     # the main loop must notice it in time
                    self._start("the main loop did not stop")

    def left_loop(self) -> None:
        """The main loop has ended: what follows (at_exit: a summary, a bag) is not timed."""
        with self._lock:
            self._loop_left = True
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None

    def teardown(self) -> None:
        """The node's work is done; the destruction of the node and context is timed."""
        with self._lock:
            self._start("the middleware teardown did not finish")

    def _start(self, what: str) -> None:
        if self._timer is None:
            self._timer = threading.Timer(EXIT_GRACE_S, self._force_exit, (what,))
            self._timer.daemon = True
            self._timer.start()

    def _force_exit(self, what: str) -> None:
        print(f"[{self.name}] {what} within {EXIT_GRACE_S:.0f} s; exiting with {self.exit_code}",
              file=sys.stderr, flush=True)
        os._exit(self.exit_code)


def spin_until_stopped(node, stop: StopRequest) -> None:
    """Run the node's callbacks until a stop signal, the context's shutdown, or, for a node with
    a ``done`` future (the simulator), until it is done; then ``node.flush()`` if it has one.
    (Not rclpy.spin_until_future_complete: the rclpy of Jazzy adds a done-callback to the
    future on every spin, ros2/rclpy#1371, which grew the simulator ~1.6 KB a slot in the
    20,000-slot soak.)"""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    done = getattr(node, "done", None)
    try:
        while not stop.requested.is_set() and rclpy.ok() and not (done and done.done()):
            executor.spin_once(timeout_sec=POLL_S)
    finally:
        executor.remove_node(node)
    if done is not None and done.done() and hasattr(node, "flush"):
        node.flush()


def run_node(factory, name: str, args=None) -> None:
    """rclpy.init, build the node, spin it until done or SIGINT/SIGTERM, report at exit, always
    try_shutdown. An invalid parameter ends the process with one line and exit code 2."""
    stop = StopRequest(name)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    clean = False   # ended as asked (done, a signal); not by an exception
    try:
        node = factory()
        spin_until_stopped(node, stop)
        clean = True
    except ConfigError as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        stop.exit_code = 2
        sys.exit(2)
    except ExternalShutdownException:   # (no KeyboardInterrupt: StopRequest takes SIGINT)
        clean = True
    finally:
        stop.left_loop()
        if node is not None:
            at_exit = getattr(node, "at_exit", None)
            if at_exit is not None:
                at_exit()
            log_drops(node)
        if clean:
            stop.exit_code = 0
        stop.teardown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def log_drops(node) -> None:
    """At exit, one line with the malformed/stale messages the node dropped, per topic, and one
    per topic it published on: ``node.published`` is a count for its one publisher
    ``node.pub`` or a mapping topic -> count."""
    # print, not the logger: the context may already be shut down after SIGINT
    guard = getattr(node, "guard", None)
    if guard is not None:
        print(f"[{node.get_name()}] dropped messages: {guard.total} {guard.summary()}",
              flush=True)
    published = getattr(node, "published", None)
    if isinstance(published, int):
        published = {node.pub.topic_name: published}
    for topic, n in (published or {}).items():
        print(f"[{node.get_name()}] published {n} messages on {topic}", flush=True)
