"""A worker's death costs at most its attempt (DESIGN.md, backends): every attempt in flight at a death runs again
alone in a fresh worker; one that kills its worker again is recorded with the cause, one that ends normally keeps
its normal record, and every other attempt's record is the serial run's.

The faults come from tests/fault_policies/faults.py (the oracle's grasps, with a fault in spawned workers only,
so the test's own process never dies); the attempt a fault hits is named by its `rng_seed`, learnt from a serial
run that records them.  Spawned workers cost about 1.2 s each to start, and each death costs a fresh one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig, ExecutionConfig
from graspsim.policy import PolicyRef
from graspsim.protocol.backends import (
    KeptRigPool,
    ProcessPoolBackend,
    SerialBackend,
    death_cause,
)
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import run_protocol

POLICY = f"{Path(__file__).parent / 'fault_policies' / 'faults.py'}:make_policy"
ATTEMPTS = 5
AGAIN = "it died again when run alone in a fresh worker"


def _run(out: Path, *policy_args: str, workers: int = 2) -> int:
    argv = ["run", "--policy", POLICY, "--objects", "primitives", "--attempts", str(ATTEMPTS), "--quiet"]
    for arg in policy_args:
        argv += ["--policy-arg", arg]
    return main([*argv, "--workers", str(workers), "--out", str(out)])


def _records(out: Path) -> dict[int, dict[str, Any]]:
    lines = (out / "attempts.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    by_index = {r["index"]: r for r in records}
    assert len(by_index) == len(records), "an attempt recorded twice"
    return by_index


def _same(record: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in record.items() if k != "timings"}


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[int, dict[str, Any]], list[int]]:
    """The serial run's records and each attempt's rng_seed (the fault policies' way to name an attempt)."""
    out = tmp_path_factory.mktemp("serial")
    seeds = out / "seeds.txt"
    assert _run(out / "run", "fault=record", f"path={seeds}", workers=1) == 0
    return _records(out / "run"), [int(line) for line in seeds.read_text().split()]


def _check_others(records: dict[int, dict[str, Any]], reference: dict[int, dict[str, Any]], culprits: set[int]) -> None:
    assert sorted(records) == list(range(ATTEMPTS))  # the run completed: nothing lost
    for i in set(records) - culprits:
        assert _same(records[i]) == _same(reference[i]), f"attempt {i} differs from the serial run's"


def _check_death(record: dict[str, Any], reference: dict[str, Any], cause: str) -> None:
    """A full record: the serial run's index, seed and scenario, the death in its outcome and error."""
    assert record["outcome"]["category"] == "policy_error" and record["outcome"]["success"] is False
    assert record["outcome"]["measurements"]["died_in"] == "policy"
    assert record["error"] == f"worker died: {cause}, in policy.predict; {AGAIN}"
    assert (record["index"], record["seed"], record["scenario"]) == (
        reference["index"],
        reference["seed"],
        reference["scenario"],
    )
    assert record["prediction"] is None and record["physics"] == {} and record["timings"]["total"] >= 0


def test_death_causes_in_words():
    assert death_cause(3) == "exit code 3"
    assert death_cause(-9) == "killed by signal 9 (SIGKILL)"
    assert death_cause(-11) == "segmentation fault (signal 11)"
    assert death_cause(-6, 2000, 1_900_000) == "out of memory (limit 2000 MB): killed by signal 6 (SIGABRT)"
    assert death_cause(-6, 2000, 1_000_000) == "killed by signal 6 (SIGABRT)"


def test_backends_read_indices_lazily_and_build_nothing_for_none(monkeypatch):
    """An empty iterator is no work (no Rig, no pool), and a generator is consumed as it is: never listed."""
    import graspsim.protocol.backends as backends

    monkeypatch.setattr(backends, "Rig", lambda config: pytest.fail("a Rig built for no attempts"))
    request = RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=1, seed=0)
    for backend in (SerialBackend(), ProcessPoolBackend(2), backends.KeptRigBackend()):
        assert list(backend.map(request, iter(()))) == []
    # no pool spawned either
    assert ProcessPoolBackend(2)._started is None


@pytest.mark.slow
def test_a_worker_that_exits_on_one_attempt_costs_that_attempt_alone(serial, tmp_path, capsys):
    reference, seeds = serial
    assert _run(tmp_path / "run", "fault=exit", "code=3", f"rng_seed={seeds[1]}") == 0
    records = _records(tmp_path / "run")
    _check_death(records[1], reference[1], "exit code 3")
    assert records[1]["outcome"]["measurements"]["worker_exitcode"] == 3
    _check_others(records, reference, {1})
    assert "a worker process died (exit code 3)" in capsys.readouterr().err


@pytest.mark.slow
def test_a_policy_that_kills_every_worker_still_completes_its_run(serial, tmp_path, capsys):
    """Every attempt a spawned worker takes kills it: each is recorded (this process ran the others, normally),
    and the run ends, exit 3 where more than half the attempts are the policy's failures."""
    reference, _ = serial
    code = _run(tmp_path / "run", "fault=exit", "code=5")
    records = _records(tmp_path / "run")
    dead = {i for i, r in records.items() if r["outcome"]["category"] == "policy_error"}
    assert dead, "no attempt reached a spawned worker"
    for i in dead:
        _check_death(records[i], reference[i], "exit code 5")
    _check_others(records, reference, dead)
    assert code == (3 if 2 * len(dead) > ATTEMPTS else 0)
    assert "policy.predict" in capsys.readouterr().err  # the exit-3 sentence names the most frequent error


@pytest.mark.slow
def test_a_segfault_in_the_policy_costs_its_attempt(serial, tmp_path):
    reference, seeds = serial
    assert _run(tmp_path / "run", "fault=segv", f"rng_seed={seeds[2]}") == 0
    records = _records(tmp_path / "run")
    _check_death(records[2], reference[2], "segmentation fault (signal 11)")
    _check_others(records, reference, {2})


@pytest.mark.slow
def test_an_outside_kill_of_a_worker_costs_nothing(serial, tmp_path, capsys):
    """kill -9 of a spawned worker in the middle of attempt 0 (the first the pool takes): the attempt runs
    again alone in a fresh worker, ends normally, and its record is the serial run's."""
    reference, seeds = serial
    pid_file = tmp_path / "pid"
    killed: list[int] = []

    def kill_when_paused() -> None:
        deadline = time.monotonic() + 120
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)  # the pid is written whole
        pid = int(pid_file.read_text())
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    killer = threading.Thread(target=kill_when_paused, daemon=True)
    killer.start()
    assert _run(tmp_path / "run", "fault=pause", f"path={pid_file}", f"rng_seed={seeds[0]}") == 0
    killer.join(5)
    assert killed
    records = _records(tmp_path / "run")
    _check_others(records, reference, set())
    assert "a worker process died (killed by signal 9 (SIGKILL)) with attempt(s) 0" in capsys.readouterr().err


@pytest.mark.slow
def test_a_policy_out_of_memory_under_the_worker_limit_costs_its_attempt(serial, tmp_path):
    """worker_memory_mb: every attempt runs in a spawned worker under RLIMIT_AS, and a policy that allocates
    without bound gets MemoryError there, its attempt's policy_error."""
    reference, seeds = serial
    config = AttemptConfig()
    config = dataclasses.replace(config, execution=ExecutionConfig(worker_memory_mb=1800))
    policy = PolicyRef(POLICY, (("fault", "hog"), ("rng_seed", str(seeds[3]))))
    run_protocol(RunRequest(config, policy, ATTEMPTS, 0), tmp_path / "run", workers=2)
    records = _records(tmp_path / "run")
    hog = records[3]
    assert hog["outcome"]["category"] == "policy_error"
    assert hog["error"].startswith("out of memory (limit 1800 MB): MemoryError"), hog["error"]
    assert hog["scenario"] == reference[3]["scenario"]
    _check_others(records, reference, {3})


@pytest.mark.slow
def test_a_kept_rig_pool_survives_a_death(serial):
    """Sweeps and sensitivity curves: the kept workers' pool is started afresh and the run goes on (attempt 2,
    in flight beside the culprit, runs again alone in the fresh pool)."""
    reference, seeds = serial
    policy = PolicyRef(POLICY, (("fault", "exit"), ("rng_seed", str(seeds[1]))))
    pool = KeptRigPool(1)
    try:
        records = {r["index"]: r for r in pool.map(RunRequest(AttemptConfig(), policy, 3, 0), iter(range(3)))}
    finally:
        pool.close()
    _check_death(records[1], reference[1], "exit code 3")
    assert _same(records[0]) == _same(reference[0]) and _same(records[2]) == _same(reference[2])


@pytest.mark.slow
def test_a_serial_run_that_died_completes_when_rerun_with_two_workers(serial, tmp_path):
    """A policy that kills the process running the command takes a serial run with it (accepted: the journal
    keeps what finished); rerun with --workers 2, the attempt it died on goes to a spawned worker, where its
    death is recorded, and the run completes."""
    reference, seeds = serial
    graspsim = [sys.executable, "-c", "import sys; from graspsim.cli import main; sys.exit(main())"]
    argv = [*graspsim, "run", "--policy", POLICY, "--objects", "primitives", "--attempts", str(ATTEMPTS), "--quiet"]
    argv += ["--policy-arg", "fault=exit", "--policy-arg", "anywhere=1", "--policy-arg", f"rng_seed={seeds[2]}"]
    argv += ["--out", str(tmp_path / "run")]
    first = subprocess.run([*argv, "--workers", "1"], capture_output=True, text=True, timeout=300)
    assert first.returncode == 3  # the policy's os._exit(3), in this process
    assert sorted(_records(tmp_path / "run")) == [0, 1]
    rerun = subprocess.run([*argv, "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    records = _records(tmp_path / "run")
    _check_death(records[2], reference[2], "exit code 3")
    _check_others(records, reference, {2})
