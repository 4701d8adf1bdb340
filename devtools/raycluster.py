"""A throwaway Ray cluster of several nodes on this machine, for the tests and the benchmarks: a
`ray start --head` and one `ray start --address ...` per further node, each with its own temporary
folder, its own ports, its CPUs and a resource named after it; removed on exit. A node can be lost
as a machine is: every process of it (its raylet, its agents, its workers) killed with SIGKILL.

Token authentication: Ray 2.61 runs with `RAY_AUTH_MODE=token` by default, and `ray start --head`
refuses to start without a token ("Token authentication is enabled but no authentication token was
found. Run `ray get-auth-token --generate` to create one, then put that token on every node of the
cluster before starting it."); every node and every driver must present the same token. The
cluster writes a token of its own (64 hex digits) into its folder and points `RAY_AUTH_TOKEN_PATH`
at it for every process it starts; `env()` is the environment a driver needs to connect. Nothing
under the home folder (`~/.ray/auth_token`) is read or written.

Stopping: `ray stop --force` is not used, as it stops every Ray process of the machine, not only
this cluster's; each node runs in a process group of its own (`ray start` in a new session), and
stopping kills that group and every descendant of it (Ray's workers make process groups of their
own), then removes the folder. It imports none of the project's packages.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

# Nodes found dead within a few seconds (the defaults: 5 missed health checks 3 s apart).
FAST_FAILURE_DETECTION = {"RAY_health_check_period_ms": "1000", "RAY_health_check_timeout_ms": "1000",
                          "RAY_health_check_failure_threshold": "3"}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ray() -> str:
    return str(Path(sys.executable).with_name("ray"))


def processes_of(group: int) -> list[int]:
    """The live processes of process group `group` and every descendant of them."""
    parent: dict[int, int] = {}
    pgid: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] == "Z":  # a zombie: dead already
            continue
        parent[int(entry)], pgid[int(entry)] = int(fields[1]), int(fields[2])
    found = {p for p, g in pgid.items() if g == group}
    grew = True
    while grew:
        more = {p for p, pp in parent.items() if pp in found and p not in found}
        found |= more
        grew = bool(more)
    return sorted(found)


class Node:
    """One `ray start`: its process group (the `ray start` process's pid) and temporary folder."""

    def __init__(self, name: str, temp_dir: Path, group: int):
        self.name, self.temp_dir, self.group = name, temp_dir, group

    def pids(self) -> list[int]:
        return processes_of(self.group)

    def kill(self) -> list[int]:
        """SIGKILL every process of the node at once, as when its machine is lost; returns their pids."""
        pids = self.pids()
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return pids


class RayCluster:
    """`RayCluster(head_cpus=1, nodes={"node2": 1})`: a head with 1 CPU and a node `node2` with 1 CPU
    (and the resource `node2`); `address` is what `ray.init` or `paws sweep --address` takes."""

    def __init__(self, *, head_cpus: int = 1, nodes: Optional[dict[str, int]] = None,
                 object_store_mib: int = 100, nice: int = 10):
        self.root = Path(tempfile.mkdtemp(prefix="paws-ray-"))
        self.token = self.root / "auth_token"
        self.head_cpus, self.node_cpus = head_cpus, dict(nodes or {})
        self.object_store = object_store_mib * 2**20
        self.nice = nice
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.nodes: dict[str, Node] = {}

    def env(self) -> dict[str, str]:
        """This process's environment with the cluster's token: for a driver, and the nodes."""
        return dict(os.environ, RAY_AUTH_TOKEN_PATH=str(self.token), RAY_AUTH_MODE="token")

    def _start(self, name: str, args: list[str], extra_env: Optional[dict[str, str]] = None) -> Node:
        temp = self.root / name
        log = self.root / f"{name}.log"
        ports = ["--node-manager-port", str(_free_port()), "--object-manager-port", str(_free_port()),
                 "--metrics-export-port", str(_free_port()), "--dashboard-agent-listen-port", str(_free_port()),
                 "--dashboard-agent-grpc-port", str(_free_port()), "--runtime-env-agent-port", str(_free_port())]
        cmd = ["nice", "-n", str(self.nice), _ray(), "start", *args, *ports, f"--temp-dir={temp}",
               f"--object-store-memory={self.object_store}", "--disable-usage-stats", "--node-ip-address=127.0.0.1"]
        with log.open("w") as out:
            proc = subprocess.Popen(cmd, env={**self.env(), **(extra_env or {})}, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            node = Node(name, temp, proc.pid)
            self.nodes[name] = node
            if proc.wait(timeout=180) != 0:
                raise RuntimeError(f"`ray start` of {name} failed:\n{log.read_text()[-3000:]}")
        return node

    def start(self) -> RayCluster:
        self.token.write_text(secrets.token_hex(32))
        self.token.chmod(0o600)
        try:
            self._start("head", ["--head", f"--port={self.port}", f"--num-cpus={self.head_cpus}",
                                 "--include-dashboard=false", f"--dashboard-port={_free_port()}",
                                 '--resources={"head": 1}'],
                        FAST_FAILURE_DETECTION)
            for name, cpus in self.node_cpus.items():
                self._start(name, [f"--address={self.address}", f"--num-cpus={cpus}", f'--resources={{"{name}": 1}}'])
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Kill every process of every node (workers included) and remove the folder."""
        try:
            for _ in range(3):  # a process forked while the others died is caught next time round
                pids = [p for node in self.nodes.values() for p in node.kill()]
                if not pids:
                    break
                time.sleep(0.5)
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> RayCluster:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()
