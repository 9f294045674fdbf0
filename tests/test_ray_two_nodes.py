"""A two-node Ray cluster on one machine, as a user starts one (`ray start --head`, then `ray start --address` on
loopback, one CPU each): `graspsim run --backend ray --ray-address` puts an actor on each node, and the records
are the local run's, timings aside.  The cluster lives in its own temporary folder and only its own processes
are stopped after (never `ray stop`, which would end every Ray on the machine)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.policy import PolicyRef
from graspsim.protocol.backends import SerialBackend
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import run_protocol

pytest.importorskip("ray")

RAY = [sys.executable, "-m", "ray.scripts.scripts"]
ATTEMPTS = 6


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes_under(folder: str) -> list[int]:
    """The pids whose command line names `folder` (the cluster's session lives there: raylets, GCS, workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if folder in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


@pytest.fixture(scope="module")
def two_nodes():
    temp = tempfile.mkdtemp(prefix="gs-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--num-cpus", "1", "--num-gpus", "0", "--disable-usage-stats"]
    env = {**os.environ, "RAY_ADDRESS": ""}
    env.pop("RAY_ADDRESS")
    try:
        subprocess.run(
            [*RAY, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--temp-dir", temp,
             "--include-dashboard", "false", *common],
            check=True, capture_output=True, env=env, timeout=120,
        )  # fmt: skip
        subprocess.run(
            [*RAY, "start", "--address", address, "--node-ip-address", "127.0.0.1", *common],
            check=True, capture_output=True, env=env, timeout=120,
        )  # fmt: skip
        yield address
    finally:
        for _ in range(2):
            for pid in _processes_under(temp):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.5)
        shutil.rmtree(temp, ignore_errors=True)


def _records(folder: Path) -> dict[int, dict]:
    lines = (folder / "attempts.jsonl").read_text().splitlines()
    return {r["index"]: {k: v for k, v in r.items() if k != "timings"} for r in map(json.loads, lines)}


@pytest.mark.slow
def test_a_run_over_two_nodes_gives_the_local_records(two_nodes, tmp_path):
    config = AttemptConfig(scene=SceneConfig(objects="primitives"))
    run_protocol(RunRequest(config, PolicyRef("oracle"), ATTEMPTS, 3), tmp_path / "local", backend=SerialBackend())
    argv = ["run", "--policy", "oracle", "--objects", "primitives", "--attempts", str(ATTEMPTS), "--seed", "3"]
    argv += ["--backend", "ray", "--ray-address", two_nodes, "--ray-actors", "2", "--quiet", "--out"]
    done = subprocess.run(
        [sys.executable, "-m", "graspsim", *argv, str(tmp_path / "cluster")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"Ray: {ATTEMPTS} attempts on 2 actors over 2 node(s)" in done.stderr
    assert _records(tmp_path / "cluster") == _records(tmp_path / "local")
