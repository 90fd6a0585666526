"""The shape every crog_ros node shares: QoS profiles, documented parameters, the request
worker (queue, busy policy, one terminal outcome per request), diagnostics, status messages and
the main() wrapper with its clean shutdown."""
from __future__ import annotations

import logging
import os
import queue
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions

from crog_msgs.msg import TaskStatus

# Subscribers of sensor streams: best-effort matches best-effort and reliable publishers alike.
SENSOR_QOS = qos_profile_sensor_data
# Publishers of sensor streams (/joint_states, camera images, camera_info), as the real drivers:
# ros2_control's joint_state_broadcaster and image_transport publish reliable keep-last, so a
# default-QoS subscriber (reliable) matches them; a best-effort one still matches too.
DRIVER_QOS = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE)
# State that a late subscriber must still get: protective stops, /robot_description.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Streamed setpoints: no sample may ever be dropped, or the arm sees a jump and stops. Keep-last
# (even 250 deep) silently overwrites the oldest samples when a loaded subscriber falls behind
# a 500 Hz stream; keep-all delivers them late instead, which the arm's jitter buffer absorbs.
COMMAND_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE)
# Status and answers are few and must not be missed by a late subscriber within a trial.
EVENT_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

PHASE_NAMES = {TaskStatus.RECEIVED: "received", TaskStatus.PERCEIVED: "perceived",
               TaskStatus.PLANNING: "planning", TaskStatus.EXECUTING: "executing",
               TaskStatus.SUCCEEDED: "succeeded", TaskStatus.FAILED: "failed"}
TERMINAL_PHASES = (TaskStatus.SUCCEEDED, TaskStatus.FAILED)


class DroppedInputs:
    """Why each input stream's last message was dropped (a malformed image, bad camera_info):
    logged (throttled) when it happens, cleared by the next good message, and appended to the
    reason of a request that then fails for lack of input."""

    def __init__(self, logger):
        self._logger = logger
        self._why: dict[str, str] = {}

    def ok(self, stream: str) -> None:
        self._why.pop(stream, None)

    def dropped(self, stream: str, err: Exception) -> None:
        self._why[stream] = str(err)
        self._logger.warn(f"{stream} dropped: {err}", throttle_duration_sec=5.0)

    def summary(self) -> str:
        return "".join(f"; last {k} dropped: {v}" for k, v in list(self._why.items()))


class StartupError(RuntimeError):
    """A node cannot start (bad parameter, checkpoint that does not load): exit with one line."""


# -- parameters ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """One node parameter: its default, what it means (shown by `ros2 param describe`), and the
    closed range a number must lie in, where one exists."""

    default: object
    description: str
    low: float | None = None
    high: float | None = None

    def descriptor(self, name: str) -> ParameterDescriptor:
        d = ParameterDescriptor(name=name, description=self.description)
        if self.low is not None:
            if isinstance(self.default, bool) or not isinstance(self.default, (int, float)):
                raise TypeError(f"parameter {name}: a range needs a number default")
            if isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low),
                                                to_value=int(self.high), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return d


def declare_parameters(node, params: dict[str, Param]) -> dict:
    """Declare every parameter with its descriptor; {name: value}. A value outside its range
    (or of the wrong type) is a StartupError naming the parameter."""
    values = {}
    for name, spec in params.items():
        try:
            node.declare_parameter(name, spec.default, spec.descriptor(name))
        except InvalidParameterValueException as err:
            raise StartupError(f"parameter {name}: {err}") from err
        values[name] = node.get_parameter(name).value
    return values


# -- diagnostics --------------------------------------------------------------------------------
DIAGNOSTICS_PERIOD = 1.0  # s (wall): published even while the simulated clock stands still


class Diagnostics:
    """One DiagnosticStatus per node on /diagnostics at 1 Hz (wall clock).

    `report()` returns (level, message, {key: value}); level is DiagnosticStatus.OK/WARN/ERROR.
    """

    def __init__(self, node, report, hardware_id: str = "crog_ros"):
        self._node, self._report, self._hw = node, report, hardware_id
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE_QOS)
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD, self.publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        try:
            level, message, values = self._report()
        except Exception as err:  # noqa: BLE001 - a broken report is itself a diagnostic
            level, message, values = DiagnosticStatus.ERROR, f"report failed: {err!r}", {}
        status = DiagnosticStatus(level=level, name=self._node.get_name(),
                                  message=message, hardware_id=self._hw,
                                  values=[KeyValue(key=k, value=str(v))
                                          for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


# -- the request worker -------------------------------------------------------------------------
class RequestWorker:
    """Runs requests one at a time in its own thread, so node callbacks only queue.

    `handle(job)` does the work and reports the job's success itself; whatever it raises
    ends the job through `fail(job, reason)`: an exception of `expected` with its own text,
    anything else as "internal: ...". A request that arrives while one runs waits in a FIFO of
    `queue_size`, or is refused at once when `refuse_when_busy`; a refused request, one left
    queued at shutdown and one whose handler raised all get `fail`, so every submitted request
    has exactly one terminal outcome.

    ``in_main_thread``: no thread of its own; `run_node` runs the loop in the process's main
    thread (`run`) and spins the executor beside it: torch inference is faster there
    (nodes/perception.py, `inference_in_main_thread`).
    """

    def __init__(self, name: str, handle, fail, queue_size: int, refuse_when_busy: bool = False,
                 expected: tuple = (), in_main_thread: bool = False):
        self._handle, self._fail = handle, fail
        self.in_main_thread = bool(in_main_thread)
        self.queue_size = max(0, int(queue_size))
        self.refuse_when_busy = bool(refuse_when_busy) or self.queue_size == 0
        self._expected = tuple(expected)
        self._jobs: queue.Queue = queue.Queue(maxsize=max(1, self.queue_size))
        self._busy = threading.Event()
        self.halt = threading.Event()  # handlers poll it: set when the node shuts down
        self._running = threading.Event()
        self._thread = None
        if not self.in_main_thread:
            self._thread = threading.Thread(target=self.run, name=name, daemon=True)
            self._thread.start()

    @property
    def busy(self) -> bool:
        return self._busy.is_set() or not self._jobs.empty()

    @property
    def waiting(self) -> int:
        return self._jobs.qsize()

    def alive(self) -> bool:
        if self._thread is not None:
            return self._thread.is_alive()
        return self._running.is_set() or not self.halt.is_set()

    def submit(self, job) -> bool:
        """Queue `job`; False (and `fail` called with the reason) when it is refused."""
        if self.halt.is_set():
            self._fail(job, "shutting down")
            return False
        if self.refuse_when_busy and self.busy:
            self._fail(job, "busy: another request is running")
            return False
        try:
            self._jobs.put_nowait(job)
        except queue.Full:
            self._fail(job, f"busy: queue full ({self.queue_size} waiting)")
            return False
        return True

    def remove(self, predicate) -> list:
        """Take the queued (not yet running) jobs matching `predicate` out of the queue."""
        taken, kept = [], []
        while True:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                break
            (taken if predicate(job) else kept).append(job)
        for job in kept:
            self._jobs.put_nowait(job)
        return taken

    def run(self, stop: threading.Event | None = None):
        """The loop: jobs one at a time until `halt` (or `stop`) is set, then every job still
        queued fails with "shutting down"."""
        self._running.set()
        while not self.halt.is_set() and not (stop is not None and stop.is_set()):
            try:
                job = self._jobs.get(timeout=0.1)
            except queue.Empty:
                continue
            self._busy.set()
            try:
                self._handle(job)
            except self._expected as err:
                self._fail(job, str(err))
            except Exception as err:  # noqa: BLE001 - every request ends with an outcome
                self._fail(job, f"internal: {err!r}")
            finally:
                self._busy.clear()
        self._running.clear()
        self._fail_queued()

    def _fail_queued(self) -> None:
        for job in self.remove(lambda _job: True):
            self._fail(job, "shutting down")

    def stop(self, timeout: float = 1.0) -> None:
        """Ask the handler to stop (it polls `halt`), fail what is queued, wait for the thread."""
        self.halt.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
        else:  # the main-thread loop has returned; fail what came in after it
            self._fail_queued()


class LatestJobWorker:
    """Runs jobs in a thread of its own, at a lower CPU priority (``nice`` steps above the
    process; Linux sets niceness per thread), newest first: a job still waiting when a newer
    one arrives is dropped and counted in ``skipped``. For work that must not delay an answer
    and whose stale results nobody needs (the overlay image of an answer already out)."""

    def __init__(self, name: str, on_error, nice: int = 10):
        self._on_error = on_error
        self._nice = int(nice)
        self._job = None
        self._cv = threading.Condition()
        self._halt = False
        self.skipped = 0
        self.last_ms: float | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job) -> None:
        with self._cv:
            if self._job is not None:
                self.skipped += 1
            self._job = job
            self._cv.notify()

    def _lower_priority(self) -> None:
        try:
            tid = threading.get_native_id()
            now = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, min(19, now + self._nice))
        except (OSError, AttributeError):  # not Linux, or not permitted: normal priority
            pass

    def _run(self) -> None:
        self._lower_priority()
        while True:
            with self._cv:
                while self._job is None and not self._halt:
                    self._cv.wait(0.1)
                if self._halt:
                    return
                job, self._job = self._job, None
            t0 = time.perf_counter()
            try:
                job()
            except Exception as err:  # noqa: BLE001 - a failed side job must not end the thread
                self._on_error(err)
            self.last_ms = (time.perf_counter() - t0) * 1e3

    def stop(self, timeout: float = 1.0) -> None:
        with self._cv:
            self._halt = True
            self._cv.notify()
        self._thread.join(timeout=timeout)


def resolve(node, future, value) -> None:
    """Complete an rclpy Future from a worker thread and wake the node's executor, so the
    coroutine (service or action callback) awaiting it resumes now, not at the next message."""
    if not future.done():
        future.set_result(value)
    executor = node.executor
    if executor is not None:
        executor.wake()


def status_msg(node, request_id: str, instruction: str, phase: int, reason: str = "",
               arm: str = "") -> TaskStatus:
    msg = TaskStatus(request_id=request_id, instruction=instruction, phase=phase,
                     node=node.get_name(), arm=arm, reason=reason)
    msg.stamp = node.get_clock().now().to_msg()
    return msg


SHUTDOWN_SIGNALS = (signal.SIGINT, signal.SIGTERM)
FLUSH_TIME = 0.3  # s of spinning after close(): terminal statuses and results still go out


def _spin(executor, stop: threading.Event, timeout: float = 0.1) -> None:
    # spin_once with a timeout, so the signal handler above runs within 0.1 s even when no
    # message arrives (Python handlers run between bytecodes, not inside rcl_wait)
    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=timeout)


def _spin_beside(executor, stop: threading.Event, worker: RequestWorker) -> None:
    """The worker's loop in this (main) thread, the executor in a thread beside it; either
    ending ends both, and an error in the executor's thread is raised here."""
    errors = []

    def spin():
        try:  # signals reach the main thread: no need to wake up every 0.1 s here
            _spin(executor, stop, timeout=1.0)
        except BaseException as err:  # noqa: BLE001 - handed to the main thread
            errors.append(err)
        finally:
            stop.set()

    spinner = threading.Thread(target=spin, name="rclpy-executor", daemon=True)
    spinner.start()
    try:
        worker.run(stop)
    finally:
        stop.set()
        executor.wake()
        spinner.join()
    if errors:
        raise errors[0]


def run_node(factory, args=None, exit_process: bool = True) -> int:
    """Create the node, spin it on a single-threaded executor, exit cleanly on Ctrl-C.

    Single-threaded on purpose: the nodes' callbacks only convert and queue (their work runs in
    their own threads), and rclpy's MultiThreadedExecutor starved them under load: with it the
    executor node's setpoint stream fell up to 0.8 s behind its schedule (p99, 125 Hz) and a
    plan was once refused for 0.79 s old joint states; single-threaded, the p99 is ~50 ms
    (bench/bench_executor_stream.py, same machine and minute). A node whose ``worker`` is a
    RequestWorker ``in_main_thread`` gets the main thread for that worker's loop; the executor
    then spins in a thread beside it.

    A StartupError (or ValueError/FileNotFoundError during construction) ends the process with a
    one-line message and exit code 1 instead of a traceback wall.

    Shutdown: the first SIGINT or SIGTERM ends the spin; the node's `close()` then stops its
    worker (the arm holds its last setpoint), the executor spins FLUSH_TIME longer so the
    terminal outcomes close() produced are delivered, and the process exits 0. rclpy's own
    signal handlers are off: with them a second Ctrl-C (a user, or `timeout -s INT`, which
    signals child and group) raised KeyboardInterrupt inside close() or destroy_node().
    Every later signal is ignored (the handler stays installed until the process exits).
    With `exit_process` the process then ends at once (os._exit, after flushing): every ROS
    entity is destroyed by then, and the interpreter's own finalisation of torch, PyBullet and
    the DDS libraries alone took 2-3 s on a loaded 2-core machine, past the 2 s a launch
    system or a user waits for a node to stop.
    """
    stop = threading.Event()

    def on_signal(_signum, _frame):
        stop.set()

    for s in SHUTDOWN_SIGNALS:
        signal.signal(s, on_signal)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    code = 0
    try:
        try:
            node = factory()
        except (StartupError, ValueError, FileNotFoundError) as err:
            print(f"[crog_ros] cannot start: {err}", file=sys.stderr, flush=True)
            return 1
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        worker = getattr(node, "worker", None)
        if worker is not None and getattr(worker, "in_main_thread", False):
            _spin_beside(executor, stop, worker)
        else:
            _spin(executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - last resort: log and exit non-zero
        traceback.print_exc()
        code = 1
    finally:
        stop.set()
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            if executor is not None and rclpy.ok():
                deadline = time.monotonic() + FLUSH_TIME
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.02)
            node.destroy_node()
        rclpy.try_shutdown()
    if exit_process:
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
