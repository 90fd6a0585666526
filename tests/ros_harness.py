"""Running real ROS processes from tests: isolated DDS domain, bounded waits, reaped processes.

Every ROS test uses `RosProcesses` (through the `ros` fixture in conftest.py): it gives the test a
domain id no other test of this run uses, keeps discovery on loopback, and kills whatever it
started when the test ends, pass or fail.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crog_ros.dds import loopback_env

REPO = Path(__file__).resolve().parent.parent
_domains = itertools.count((os.getpid() % 40) * 5 + 20)


def ros_env(domain_id: int) -> dict:
    env = loopback_env(domain_id)
    env["AMENT_PREFIX_PATH"] = sys.prefix
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OMP_NUM_THREADS", "2")
    return env


class RosProcesses:
    def __init__(self, domain_id: int | None = None):
        self.domain_id = domain_id if domain_id is not None else next(_domains) % 200
        self.env = ros_env(self.domain_id)
        self.procs: list[subprocess.Popen] = []
        self.logs: dict[int, str] = {}

    def start(self, args: list[str], log: bool = True, **kwargs) -> subprocess.Popen:
        """Start a process in this test's domain.

        With `log` (nodes), output goes to a file (`self.log(proc)` reads it) so a chatty node
        can never block on a full pipe; otherwise stdout/stderr are pipes for `wait`.
        """
        if log:
            out = tempfile.NamedTemporaryFile("w+", prefix="ros_", suffix=".log", delete=False)
            kwargs.update(stdout=out, stderr=subprocess.STDOUT)
        else:
            kwargs.update(stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        proc = subprocess.Popen(args, env=self.env, text=True, start_new_session=True, **kwargs)
        if log:
            self.logs[proc.pid] = out.name
            out.close()
        self.procs.append(proc)
        return proc

    def log(self, proc: subprocess.Popen) -> str:
        with open(self.logs[proc.pid]) as f:
            return f.read()

    def python(self, *args: str, **kwargs) -> subprocess.Popen:
        return self.start([sys.executable, *args], log=False, **kwargs)

    @staticmethod
    def wait(proc: subprocess.Popen, timeout: float) -> tuple[int, str, str]:
        """Bounded wait: returns (rc, stdout, stderr); kills the process on timeout."""
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill(proc)
            out, err = proc.communicate()
            raise AssertionError(
                f"process {proc.args} did not finish within {timeout} s"
                f"\nstdout:\n{out}\nstderr:\n{err}"
            ) from None
        return proc.returncode, out, err

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    continue
        deadline = time.monotonic() + 5.0
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _kill(proc)
            for stream in (proc.stdout, proc.stderr):
                if stream:
                    stream.close()
        for path in self.logs.values():
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass


def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=5)


def wait_until(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    """Poll `predicate` until it returns something truthy; AssertionError after `timeout`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class RosClient:
    """An rclpy node in the test process, in the test's private domain (its own Context)."""

    def __init__(self, domain_id: int, name: str = "test_client"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ.update(loopback_env())
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            self.executor.spin_once(timeout_sec=0.02)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def collect(self, msg_type, topic: str, qos=10) -> list:
        """Subscribe now; the returned list fills while the client spins."""
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def call(self, srv_type, name: str, request, timeout: float = 60.0):
        client = self.node.create_client(srv_type, name)
        self.spin_until(lambda: client.service_is_ready(), timeout, f"service {name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"response of {name}")
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
