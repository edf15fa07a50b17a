"""The main() of every wpmec node: init, spin, report what was dropped and published, shut down;
and ``WpmecNode``, the base that declares what it needs of a node.

SIGINT and SIGTERM are taken by ``StopRequest``, not by rclpy's handler: the main loop sees the
request within ``POLL_S`` and stops in order (the node's ``at_exit``, the exit
report, then the node and the context are destroyed). Two clocks bound a hang, so that a
container or a supervisor never has to SIGKILL a node that has done its work: a main loop that
does not notice the signal within ``EXIT_GRACE_S`` ends the process with 1, and a teardown (after
the report) that does not finish within ``EXIT_GRACE_S`` ends it with the exit code it would have
had. (Seen a few times in the test suite: Fast DDS 2.14 waiting in
``DomainParticipant::set_listener`` while rmw destroys the participant, for more than 10 s.)
rclpy holds the GIL in those calls (``destroy_node`` waits in ``rcl_node_fini`` with it), so a
Python timer cannot fire while they hang: each clock is also a kernel timer (``ExitTimer``) whose
expiry calls the C library's ``_exit`` on a thread of its own, ``EXIT_BACKSTOP_S`` after the
Python timer, which ends a process stuck in C, and in the interpreter's finalization, too.

Health and the run: every node publishes its counters on /diagnostics (``publish_health``,
once a second of steady time, so also before the run's /clock starts, when a run ends and at
exit; ``wpmec_msgs_py.health``). A node that
``follow_run``s takes /wpmec/run: on a new run id (a new world) it calls ``on_new_run`` (the
decision nodes start over), on the run's end ``on_run_end``: it reports its counters with
``ended_run`` and, unless its parameter ``stay_up`` is true, its work is done (exit 0).

The executor (``make_executor``) is rclpy's EventsExecutor: its waiting and dispatch are C++,
where the Python ``SingleThreadedExecutor`` rebuilds its wait set (every subscription, timer,
service and QoS event handler of the node) on every wake, which cost more CPU than the rest of
a slot (docs/benchmarks.md, "Where a graph slot's time goes"). ``WPMEC_EXECUTOR=single``
selects the Python one, for comparison (``tests/benchmarks/bench_graph.py --executor``).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable

import rclpy
import rclpy.task
from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import InputGuard
from wpmec_msgs_py.health import (LatencyStat, RunInfo, health_array, health_to_status,
                                  run_from_msg)

from .config import ConfigError, param
from .ros_params import declare_dataclass, read_dataclass

POLL_S = 0.1          # how often the main loop looks at the stop request when idle
EXIT_GRACE_S = 5.0    # the longest the loop may take to notice a stop, or the teardown to finish
EXIT_BACKSTOP_S = 1.0  # after the grace: the kernel timer, for a hang that holds the GIL
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
HEALTH_PERIOD_S = 1.0  # how often a node publishes its counters on /diagnostics
HEALTH_FLUSH_S = 0.5   # the longest a node waits for its last status to be acknowledged
EXECUTOR_ENV = "WPMEC_EXECUTOR"   # events (the default) or single: see make_executor
EXECUTORS = ("events", "single")


@dataclass(frozen=True)
class FollowerParams:
    """What a node that follows the run (/wpmec/run) does when the run ends."""
    stay_up: bool = param(False, "stay up when the run ends and start over on the simulator's "
                          "next world (a new run id); false: exit 0 when the run ends")


class _Sigval(ctypes.Union):
    _fields_ = [("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p)]


class _SigevThread(ctypes.Structure):
    _fields_ = [("function", ctypes.c_void_p), ("attributes", ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    _fields_ = [("pad", ctypes.c_int * 12), ("thread", _SigevThread)]


class _Sigevent(ctypes.Structure):
    """Linux's struct sigevent (64 bytes: the union is padded to 12 ints)."""
    _fields_ = [("value", _Sigval), ("signo", ctypes.c_int), ("notify", ctypes.c_int),
                ("un", _SigevUnion)]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("interval", _Timespec), ("value", _Timespec)]


_SIGEV_THREAD, _CLOCK_MONOTONIC = 2, 1


def _libc_timers():
    """(timer_create, timer_settime, the address of _exit), or None where the C library has no
    POSIX timers (glibc before 2.34 keeps them in librt)."""
    for name in (None, ctypes.util.find_library("rt")):
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            create, settime = lib.timer_create, lib.timer_settime
            exit_address = ctypes.cast(ctypes.CDLL(None)._exit, ctypes.c_void_p).value
        except (OSError, AttributeError, TypeError):
            continue
        create.argtypes = [ctypes.c_int, ctypes.POINTER(_Sigevent),
                           ctypes.POINTER(ctypes.c_void_p)]
        settime.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(_Itimerspec),
                            ctypes.c_void_p]
        return create, settime, exit_address
    return None


class ExitTimer:
    """A kernel timer that ends the process with ``code`` after ``seconds``, without the GIL:
    at its expiry the C library starts a thread that calls ``_exit(code)`` (SIGEV_THREAD, the
    code passed as the sigval). Nothing is flushed then: print before arming it. ``cancel``
    disarms it. Where POSIX timers are missing it does nothing (``armed`` is false)."""

    def __init__(self, seconds: float, code: int):
        self.armed = False
        self._timer = ctypes.c_void_p()
        libc = _libc_timers()
        if libc is None:
            return
        create, self._settime, exit_address = libc
        event = _Sigevent(notify=_SIGEV_THREAD)
        event.value.sival_int = code
        event.un.thread.function = exit_address
        if create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(self._timer)) != 0:
            return
        whole = int(seconds)
        spec = _Itimerspec(value=_Timespec(whole, int((seconds - whole) * 1e9)))
        self.armed = self._settime(self._timer, 0, ctypes.byref(spec), None) == 0

    def cancel(self) -> None:
        if self.armed:
            self._settime(self._timer, 0, ctypes.byref(_Itimerspec()), None)
            self.armed = False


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
        self._backstop: ExitTimer | None = None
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
                self._backstop.cancel()
                self._timer = self._backstop = None

    def teardown(self) -> None:
        """The node's work is done; the destruction of the node and context is timed. A stop
        signal from now on is ignored: the process is ending anyway, and at interpreter
        finalization Python puts back the default handlers, under which a SIGINT (a
        supervisor stopping a node that has just ended by itself with its run) would end it
        with -2 instead of its exit code."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        with self._lock:
            self._start("the middleware teardown did not finish")

    def _start(self, what: str) -> None:
        if self._timer is None:
            self._timer = threading.Timer(EXIT_GRACE_S, self._force_exit, (what,))
            self._timer.daemon = True
            self._timer.start()
            # silent, for when the Python timer cannot run (a hang in C that holds the GIL)
            self._backstop = ExitTimer(EXIT_GRACE_S + EXIT_BACKSTOP_S, self.exit_code)

    def _force_exit(self, what: str) -> None:
        print(f"[{self.name}] {what} within {EXIT_GRACE_S:.0f} s; exiting with {self.exit_code}",
              file=sys.stderr, flush=True)
        os._exit(self.exit_code)


class NodeFailure(Exception):
    """An error that ends a node with exit code 1 and one line naming it, no traceback (the
    recorder's bag errors)."""


class CountingPublisher:
    """A publisher that counts what it publishes into its node's ``published`` (by the topic it
    publishes on, after remapping)."""

    def __init__(self, publisher, counts: Counter):
        self._publisher, self._counts = publisher, counts
        self._topic = publisher.topic_name
        counts[self._topic] += 0    # listed at exit even when nothing was sent

    def publish(self, msg) -> None:
        self._publisher.publish(msg)
        self._counts[self._topic] += 1

    def __getattr__(self, name):
        return getattr(self._publisher, name)


class WpmecNode(Node):
    """What ``run_node`` needs of a node, declared: every wpmec node is one.

    ``guard``: the node's InputGuard (None: it decodes no input), its drops are reported at
    exit. ``published``: messages sent per topic, reported at exit; ``publisher`` creates the
    publishers that count into it. ``done``: a future the node sets when its work is done (the
    simulator after its last slot; None: run until stopped). ``run`` is the main loop,
    ``flush`` what follows a done node's loop, ``at_exit`` what the node does once its loop has
    ended, however it ended (not timed; a NodeFailure there ends the process with 1)."""

    def __init__(self, name: str):
        super().__init__(name)
        self.guard: InputGuard | None = None
        self.published: Counter[str] = Counter()
        self.done: rclpy.task.Future | None = None
        self.latency = LatencyStat()     # handling time of the node's input
        self.restarts = 0                # worlds started over (decision nodes), resumes
        self.run_info: RunInfo | None = None
        self.stay_up = False
        self._ended_run: str | None = None     # the run whose end announcement was taken
        self.reported_end: str | None = None   # the run whose end the node has reported
        t = T.topic(T.DIAGNOSTICS)
        self._health_pub = self.create_publisher(t.msg_class, t.name, t.qos)
        # on the steady clock: a node on sim time (the decision nodes) reports before the
        # simulator's /clock starts, and while it waits for a run
        self._health_timer = self.create_timer(HEALTH_PERIOD_S, self.publish_health,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- health ---------------------------------------------------------------------------------
    def counters(self) -> dict[str, Any]:
        """What the node reports on /diagnostics (``wpmec_msgs_py.health``)."""
        c: dict[str, Any] = {"published": dict(self.published),
                             "dropped": self.guard.summary() if self.guard is not None else {},
                             "restarts": self.restarts}
        if self.latency.count:
            c["latency_s"] = self.latency.as_dict()
        if self.run_info is not None:
            c["run_id"] = self.run_info.run_id
        if self.reported_end is not None:    # in every later status too (the exit's)
            c["ended_run"] = self.reported_end
        return c

    def publish_health(self, message: str = "running", **extra: Any) -> None:
        status = health_to_status(self.get_name(), {**self.counters(), **extra}, message)
        ns = time.time_ns()
        try:
            self._health_pub.publish(health_array(
                status, Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))
        except Exception:   # noqa: BLE001 - the context is gone (a stop during shutdown)
            pass

    def flush_health(self, timeout: float = HEALTH_FLUSH_S) -> None:
        try:
            self._health_pub.wait_for_all_acked(Duration(seconds=timeout))
        except Exception:   # noqa: BLE001
            pass

    # -- the run ----------------------------------------------------------------------------------
    def follow_run(self, subscribe: bool = True) -> None:
        """Declare ``stay_up`` and take /wpmec/run (``subscribe=False``: the node hands each
        announcement to ``take_run`` itself, as the recorder, which takes it raw)."""
        declare_dataclass(self, FollowerParams)
        self.stay_up = read_dataclass(self, FollowerParams).stay_up
        if self.done is None:
            self.done = rclpy.task.Future()
        if subscribe:
            t = T.topic(T.RUN)
            self.create_subscription(t.msg_class, t.name, self._on_run_msg, t.qos)

    def _on_run_msg(self, msg) -> None:
        info = run_from_msg(msg)
        if info is not None:
            self.take_run(info)

    def take_run(self, info: RunInfo) -> None:
        """A /wpmec/run announcement: a new world (logged once, counted) or the end of this
        one."""
        known = self.run_info
        if known is not None and info.run_id != known.run_id:
            self.restarts += 1
            self.get_logger().warning(f"new world: run {info.run_id} (was {known.run_id}); "
                                      "starting over")
            self.run_info = info
            self.on_new_run(info)
        else:
            if known is None:
                self.get_logger().info(f"following run {info.run_id}")
            self.run_info = info
        if info.ended and self._ended_run != info.run_id:
            self._ended_run = info.run_id
            self.on_run_end(info)

    def on_new_run(self, info: RunInfo) -> None:
        """The simulator started a new world: forget the last one's slots."""

    def on_run_end(self, info: RunInfo) -> None:
        """The run ended: report, and end unless ``stay_up``."""
        self.reported_end = info.run_id
        self.publish_health("run ended")
        if not self.stay_up and self.done is not None and not self.done.done():
            self.done.set_result(True)

    def publisher(self, name: str) -> CountingPublisher:
        """A counting publisher on the registry topic ``name`` with its type and QoS."""
        t = T.topic(name)
        return CountingPublisher(self.create_publisher(t.msg_class, t.name, t.qos),
                                 self.published)

    def run(self, stop: StopRequest) -> None:
        """The main loop: until a stop signal, the context's shutdown or ``done``."""
        spin_until_stopped(self, stop)

    def flush(self) -> None:
        """After the loop of a node that is done: hand what it just published over."""
        self.flush_health()

    def at_exit(self) -> None:
        """After the main loop, before the exit report."""


def readers_matched(node: Node, subscriptions) -> bool:
    """Each of ``node``'s subscriptions has matched every publisher that ``node`` has
    discovered on its topic, and one at least (a publisher sees a match before its subscriber
    does: this is the subscriber's side)."""
    return all(sub.get_publisher_count() >= max(1, node.count_publishers(sub.topic_name))
               for sub in subscriptions)


def make_executor():
    """The executor a node spins: rclpy's EventsExecutor, or with ``WPMEC_EXECUTOR=single``
    its Python SingleThreadedExecutor. Both are spun by ``spin_once(timeout_sec=POLL_S)``, so
    a stop request is seen within POLL_S either way."""
    kind = os.environ.get(EXECUTOR_ENV, "") or EXECUTORS[0]
    if kind == "events":
        return EventsExecutor()
    if kind == "single":
        return SingleThreadedExecutor()
    raise ConfigError(f"{EXECUTOR_ENV}: {kind!r} is not one of {', '.join(EXECUTORS)}")


def spin_until_stopped(node: WpmecNode, stop: StopRequest) -> None:
    """Run the node's callbacks until a stop signal, the context's shutdown, or, for a node with
    a ``done`` future (the simulator), until it is done; then ``node.flush()``.
    (Not rclpy.spin_until_future_complete: the rclpy of Jazzy adds a done-callback to the
    future on every spin, ros2/rclpy#1371, which grew the simulator ~1.6 KB a slot in the
    20,000-slot soak.)"""
    executor = make_executor()
    executor.add_node(node)
    done = node.done
    try:
        while not stop.requested.is_set() and rclpy.ok() and not (done and done.done()):
            executor.spin_once(timeout_sec=POLL_S)
    finally:
        executor.remove_node(node)
    if done is not None and done.done():
        node.flush()


def run_node(factory: Callable[[], WpmecNode], name: str, args=None) -> None:
    """rclpy.init, build the node, run its main loop until done or SIGINT/SIGTERM, ``at_exit``,
    report at exit, always try_shutdown. An invalid parameter ends the process with one line and
    exit code 2, a NodeFailure with one line and 1."""
    stop = StopRequest(name)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = None     # None: ended by an unexpected exception (it propagates, exit code 1)
    try:
        node = factory()
        node.run(stop)
        code = 0
    except ConfigError as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        code = 2
    except NodeFailure as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        code = 1
    except ExternalShutdownException:   # (no KeyboardInterrupt: StopRequest takes SIGINT)
        code = 0
    finally:
        stop.left_loop()
        if node is not None:
            try:
                node.at_exit()
            except NodeFailure as exc:
                print(f"{name}: {exc}", file=sys.stderr)
                code = 1
            report_exit(node)
        stop.exit_code = 1 if code is None else code
        stop.teardown()
        if node is not None:
            node.publish_health("exited")
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)


def report_exit(node: WpmecNode) -> None:
    """At exit, one line with the malformed/stale messages the node dropped, per topic, and one
    per topic it published on."""
    # print, not the logger: the context may already be shut down after SIGINT
    if node.guard is not None:
        print(f"[{node.get_name()}] dropped messages: {node.guard.total} "
              f"{node.guard.summary()}", flush=True)
    for topic, n in node.published.items():
        print(f"[{node.get_name()}] published {n} messages on {topic}", flush=True)
