"""The demo's OS processes: start the three nodes, notice crashes, restart, reap (no rclpy).

Each node runs as its own process (its console script), in its own session so a Ctrl-C in the
terminal reaches only the demo, which then stops the nodes in order: SIGINT (rclpy shuts down
cleanly and its DDS participant leaves), SIGKILL after a grace period. PR_SET_PDEATHSIG makes the
kernel send SIGTERM (also a clean rclpy shutdown) to a node whose demo died without reaping it.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from crog_ros.dds import loopback_env
from crog_ros.demo.scoring import read_rss_kb

NODES = ("arm", "perception", "grasp_executor")
# Fast DDS default port mapping (RTPS spec): unicast metatraffic port of participant p in
# domain d is 7410 + 250 d + 2 p; the highest domain id it can map is 232.
PB, DG, PG, D1 = 7400, 250, 2, 10
MAX_DOMAIN = 232

try:
    _libc = ctypes.CDLL("libc.so.6", use_errno=True)
    _prctl = _libc.prctl
except (OSError, AttributeError):  # not Linux
    _prctl = None
PR_SET_PDEATHSIG = 1


def _child_setup() -> None:  # runs in the child between fork and exec
    if _prctl is not None:
        _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def domain_ports(domain: int, participants: int = 4) -> list[int]:
    return [PB + DG * domain + D1 + PG * p for p in range(participants)]


def domain_in_use(domain: int, participants: int = 4) -> bool:
    """True if any of the first participants' unicast discovery ports of `domain` is bound."""
    for port in domain_ports(domain, participants):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return True
    return False


def choose_domain(seed: int | None = None) -> int:
    """A domain id in 1..MAX_DOMAIN-1 that no local DDS participant uses right now."""
    start = (os.getpid() if seed is None else seed) % (MAX_DOMAIN - 1)
    for k in range(MAX_DOMAIN - 1):
        d = 1 + (start + 7 * k) % (MAX_DOMAIN - 1)
        if not domain_in_use(d):
            return d
    raise RuntimeError("every ROS domain id on this machine seems to be in use")


def ros_env(domain: int, base: dict | None = None) -> dict:
    """Loopback discovery, the private domain and the Fast DDS profile (crog_ros.dds)."""
    env = loopback_env(domain, base)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OMP_NUM_THREADS", "2")
    return env


def find_executable(name: str) -> str:
    """The node's console script: next to this interpreter (venv), in lib/crog_ros (ament), or
    on PATH."""
    here = Path(sys.executable).parent / name
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    try:
        from ament_index_python.packages import get_package_prefix

        lib = Path(get_package_prefix("crog_ros")) / "lib" / "crog_ros" / name
        if lib.is_file() and os.access(lib, os.X_OK):
            return str(lib)
    except Exception:  # noqa: BLE001 - no ament index: fall through to PATH
        pass
    found = shutil.which(name)
    if found:
        return found
    raise FileNotFoundError(f"executable '{name}' not found (is crog_ros installed, with its "
                            f"nodes registered? run `make setup`)")


def ros_args(params: dict) -> list[str]:
    """`--ros-args -p k:=v ...` with values spelled so the node gets the declared type."""
    out = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            s = "true" if v else "false"
        elif isinstance(v, float):
            s = repr(float(v))
        elif isinstance(v, int):
            s = str(v)
        else:
            s = str(v)
            if s == "":
                continue  # an empty string would parse as null: keep the node's default
        out += ["-p", f"{k}:={s}"]
    return out


@dataclass
class ManagedNode:
    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    starts: int = 0
    exits: list[dict] = field(default_factory=list)
    pids: list[int] = field(default_factory=list)
    _log: object = None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class System:
    """The three node processes of one demo run."""

    def __init__(self, node_params: dict[str, dict], domain: int, log_dir: Path,
                 names=NODES, stop_timeout: float = 8.0, executables: dict | None = None):
        self.domain = domain
        self.env = ros_env(domain)
        self.stop_timeout = stop_timeout
        log_dir.mkdir(parents=True, exist_ok=True)
        exes = executables or {}
        self.nodes = {n: ManagedNode(n, [exes.get(n) or find_executable(n),
                                         *ros_args(node_params.get(n, {}))],
                                     log_dir / f"{n}.log") for n in names}

    def start(self, name: str) -> None:
        node = self.nodes[name]
        if node.alive():
            return
        if node._log is None:
            node._log = open(node.log_path, "a", buffering=1)  # noqa: SIM115 - kept open
        node._log.write(f"\n===== start {node.starts + 1}: {' '.join(node.argv)}\n")
        node.proc = subprocess.Popen(node.argv, env=self.env, stdout=node._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, preexec_fn=_child_setup)
        node.starts += 1
        node.pids.append(node.proc.pid)

    def start_all(self) -> None:
        for name in self.nodes:
            self.start(name)

    def crashed(self) -> list[str]:
        """Nodes that were started and have exited since (recorded once each)."""
        out = []
        for node in self.nodes.values():
            if node.proc is not None and node.proc.poll() is not None:
                rc = node.proc.returncode
                if not node.exits or node.exits[-1].get("pid") != node.proc.pid:
                    node.exits.append({"pid": node.proc.pid, "rc": rc, "time": time.time()})
                out.append(node.name)
        return out

    def describe_exit(self, name: str) -> str:
        node = self.nodes[name]
        rc = node.proc.returncode if node.proc else None
        return f"{name} exited with code {rc} (log: {node.log_path})"

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = self.nodes[name].log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def restart(self, name: str) -> None:
        self.stop(name)
        self.start(name)

    def stop(self, name: str) -> None:
        self._stop([self.nodes[name]])

    def stop_all(self) -> None:
        # Clients first, the clock owner last, so no node sees its clock vanish mid-shutdown.
        order = [n for n in ("grasp_executor", "perception") if n in self.nodes]
        order += [n for n in self.nodes if n not in order]
        self._stop([self.nodes[n] for n in order])
        for node in self.nodes.values():
            if node._log is not None:
                node._log.close()
                node._log = None

    def _stop(self, nodes: list[ManagedNode]) -> None:
        running = [n for n in nodes if n.alive()]
        for n in running:
            _signal(n.proc, signal.SIGINT)
        deadline = time.monotonic() + self.stop_timeout
        for n in running:
            try:
                n.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal(n.proc, signal.SIGKILL)
                try:
                    n.proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass

    def rss_kb(self) -> dict[str, float | None]:
        return {n: (read_rss_kb(node.pid) if node.alive() else None)
                for n, node in self.nodes.items()}

    def leftover_pids(self) -> list[int]:
        """Every pid this run started that still exists (should be empty after stop_all)."""
        left = []
        for node in self.nodes.values():
            for pid in node.pids:
                if _pid_alive(pid):
                    left.append(pid)
        return left

    def summary(self) -> dict:
        return {n: {"starts": node.starts, "restarts": max(0, node.starts - 1),
                    "exits": node.exits, "pids": node.pids, "log": str(node.log_path)}
                for n, node in self.nodes.items()}


def _signal(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        try:
            proc.send_signal(sig)
        except ProcessLookupError:
            pass


def _pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    except (FileNotFoundError, IndexError):
        return False
