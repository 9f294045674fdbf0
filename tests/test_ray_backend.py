"""--backend ray on a real local Ray (`ray.init(num_cpus=2)`): the records of the local backend for a run, a
sweep's cells and a dataset's scenes; an actor killed mid-run loses nothing; one that dies twice on an attempt is
recorded as the local pool records it.  Timings aside, every record equals the serial run's.

The faults come from tests/fault_policies/faults.py with `anywhere=1`: on Ray no attempt runs in this process (the
driver only probes the policy at load, whose observation never carries an attempt's rng_seed), so a fault fires
in an actor only.  Each actor costs about 1.5 s to start and build its Rig; each death one more.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import GraspsimError
from graspsim.policy import PolicyRef
from graspsim.protocol.backends import SerialBackend
from graspsim.protocol.ray_backend import AGAIN, RayBackend
from graspsim.protocol.ray_cluster import RaySettings, actor_options
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import run_protocol
from graspsim.registry import PolicyEntry

ray = pytest.importorskip("ray")  # `make test` installs the extra; a bare install skips these

FAULTS = f"{Path(__file__).parent / 'fault_policies' / 'faults.py'}:make_policy"
CONFIG = AttemptConfig(scene=SceneConfig(objects="primitives"))
ATTEMPTS = 5


def _same(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k != "timings"}


def _journal(folder: Path) -> dict[int, dict[str, Any]]:
    records = [json.loads(line) for line in (folder / "attempts.jsonl").read_text().splitlines()]
    by_index = {r["index"]: _same(r) for r in records}
    assert len(by_index) == len(records), "an attempt recorded twice"
    return by_index


def _faulty(**args: Any) -> PolicyRef:
    return PolicyRef(FAULTS, tuple(sorted({"anywhere": 1, **args}.items())))


@pytest.fixture(scope="module")
def local_ray():
    # "local": a Ray of its own, never a cluster another test (or a user) started on this machine
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning", log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[int, dict[str, Any]], list[int]]:
    """The serial run's records and each attempt's rng_seed (how the fault policies name an attempt)."""
    out = tmp_path_factory.mktemp("serial")
    seeds = out / "seeds.txt"
    request = RunRequest(CONFIG, _faulty(fault="record", path=str(seeds)), ATTEMPTS, 0)
    run_protocol(request, out / "run", backend=SerialBackend())
    return _journal(out / "run"), [int(line) for line in seeds.read_text().split()]


@pytest.fixture(scope="module")
def backend(local_ray):
    """Two actors kept for the module's runs, as a sweep keeps them for its cells (a death replaces one)."""
    kept = RayBackend(RaySettings(actors=2))
    yield kept
    kept.close()


def _ray_run(backend: RayBackend, out: Path, policy: PolicyRef) -> dict[int, dict[str, Any]]:
    run_protocol(RunRequest(CONFIG, policy, ATTEMPTS, 0), out, backend=backend)
    return _journal(out)


def _without_policy_args(records: dict[int, dict[str, Any]]) -> dict[int, dict[str, Any]]:
    return {i: {k: v for k, v in r.items() if k != "policy"} for i, r in records.items()}


@pytest.mark.slow
def test_a_run_on_ray_actors_gives_the_serial_runs_records(backend, serial, tmp_path):
    reference, _ = serial
    records = _ray_run(backend, tmp_path / "ray", _faulty(fault="record", path=str(tmp_path / "seeds.txt")))
    assert sorted(records) == list(range(ATTEMPTS))
    assert _without_policy_args(records) == _without_policy_args(reference)


@pytest.mark.slow
def test_an_actor_killed_mid_run_loses_nothing(backend, serial, tmp_path, capsys):
    """kill -9 of the actor running attempt 2: it runs again alone on a fresh actor and ends normally (the
    fault pauses only where its file is absent); the attempts queued behind it go to the other actor."""
    reference, seeds = serial
    pid_file = tmp_path / "pid"
    killed: list[int] = []

    def kill_when_paused() -> None:
        deadline = time.monotonic() + 60
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        if pid_file.exists():
            time.sleep(0.2)
            pid = int(pid_file.read_text())
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    killer = threading.Thread(target=kill_when_paused, daemon=True)
    killer.start()
    records = _ray_run(backend, tmp_path / "ray", _faulty(fault="pause", path=str(pid_file), rng_seed=seeds[2]))
    killer.join(5)
    assert killed, "the pausing attempt never started"
    assert _without_policy_args(records) == _without_policy_args(reference)  # nothing lost, nothing changed
    err = capsys.readouterr().err
    assert "a Ray actor died" in err and "running attempt 2: it runs again alone on a fresh actor" in err


@pytest.mark.slow
def test_an_attempt_that_kills_its_actor_twice_is_recorded_with_the_death(backend, serial, tmp_path):
    reference, seeds = serial
    records = _ray_run(backend, tmp_path / "ray", _faulty(fault="exit", code=3, rng_seed=seeds[1]))
    dead = records.pop(1)
    assert dead["outcome"]["category"] == "policy_error" and dead["outcome"]["success"] is False
    assert dead["outcome"]["measurements"]["died_in"] == "policy"
    assert dead["error"].startswith("worker died: ") and dead["error"].endswith(f"in policy.predict; {AGAIN}")
    assert (dead["seed"], dead["scenario"]) == (reference[1]["seed"], reference[1]["scenario"])
    others = {i: r for i, r in reference.items() if i != 1}
    assert _without_policy_args(records) == _without_policy_args(others)


@pytest.mark.slow
def test_a_sweeps_cells_on_ray_are_the_local_sweeps(backend, tmp_path):
    from graspsim.studies.sweep import SweepRequest, run_sweep

    request = SweepRequest(CONFIG, (PolicyRef("oracle"), PolicyRef("heuristic")), ("normal",), attempts=3, seed=4)
    run_sweep(request, tmp_path / "local", workers=1)
    summary = run_sweep(request, tmp_path / "ray", backend=backend)
    for cell in summary["cells"]:
        folder = cell["folder"]
        assert _journal(tmp_path / "ray" / folder) == _journal(tmp_path / "local" / folder), folder


@pytest.mark.slow
def test_a_dataset_labelled_on_ray_is_the_local_one(backend, tmp_path):
    from graspsim.dataset.generate import GenerateRequest, generate
    from graspsim.dataset.store import Dataset, scene_dir

    backend.close(leave=False)  # its two actors hold the cluster's two CPUs (a later run starts new ones)

    request = GenerateRequest(CONFIG, scenes=2, candidates=2, negatives=1, lights=("normal",))
    generate(request, tmp_path / "local")
    generate(request, tmp_path / "ray", ray=RaySettings(actors=2))
    local, there = Dataset.open(tmp_path / "local"), Dataset.open(tmp_path / "ray")
    assert there.scenes() == local.scenes() == [0, 1]
    for index in (0, 1):
        assert {**there.labels(index), "timing": None} == {**local.labels(index), "timing": None}
        for image in ("rgb_normal.png", "depth.png", "mask.png"):
            a, b = scene_dir(tmp_path / "ray", index) / image, scene_dir(tmp_path / "local", index) / image
            assert a.read_bytes() == b.read_bytes(), (index, image)


def test_actor_resources_come_from_the_flags_then_the_policy_entry():
    gpu_entry = PolicyEntry("gpu-net", lambda: None, "depth", "x", baseline=True, resources={"num_gpus": 1})
    assert actor_options(RaySettings(), gpu_entry.resources)["num_gpus"] == 1.0
    assert (
        actor_options(RaySettings(gpus=0.5, cpus=2), gpu_entry.resources)["num_cpus"] == 2
        and actor_options(RaySettings(gpus=0.5), gpu_entry.resources)["num_gpus"] == 0.5
    )
    plain = actor_options(RaySettings(), {}, memory_mb=3000)
    assert (plain["num_cpus"], plain["num_gpus"], plain["memory"]) == (1.0, 0.0, 3000 << 20)
    assert plain["max_restarts"] == 0  # a dead actor's attempts are the backend's to re-run
    with pytest.raises(Exception, match="resources 'gpus'"):
        PolicyEntry("bad", lambda: None, "depth", "x", baseline=True, resources={"gpus": 1})


def test_more_actors_than_the_cluster_holds_is_refused_before_any_attempt(local_ray, tmp_path):
    backend = RayBackend(RaySettings(actors=9))
    try:
        with pytest.raises(GraspsimError, match="--ray-actors 9: the Ray cluster holds 2 actors"):
            run_protocol(RunRequest(CONFIG, PolicyRef("oracle"), 3, 0), tmp_path / "run", backend=backend)
    finally:
        backend.close()
    assert not (tmp_path / "run" / "attempts.jsonl").exists()


def test_a_policy_that_cannot_load_on_an_actor_is_refused_in_its_own_words(local_ray, tmp_path, monkeypatch):
    """The driver's probe loads the policy; where only the actors fail (a file the nodes lack, say), the run
    stops with the policy's own sentence, not Ray's traceback."""
    from graspsim.protocol import runner

    monkeypatch.setattr(runner, "validate_request", lambda request, loaded=None: loaded and loaded() or {})
    missing = PolicyRef(f"{tmp_path / 'absent.py'}:make_policy")
    backend = RayBackend(RaySettings(actors=1))
    try:
        with pytest.raises(GraspsimError) as raised:
            run_protocol(RunRequest(CONFIG, missing, 2, 0), tmp_path / "run", backend=backend)
    finally:
        backend.close()
    assert "absent.py" in str(raised.value) and "ray::" not in str(raised.value)
