"""The per-attempt policy time limit: a policy that hangs becomes that attempt's policy_error, with the limit in
the record, and the run goes on; the other attempts are what they would have been."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import pytest

from graspsim.policy import PolicyRef
from graspsim.protocol.protocol_file import load_protocol
from graspsim.protocol.runner import run_protocol
from graspsim.records import read_journal
from graspsim.time_limit import PolicyTimeout, call_with_time_limit

SLEEPY, AWAKE = "box_cube_45", "box_flat_80x50x25"
PROTOCOL = f"""
name = "hang"
seed = 0
attempts = 4
[scene]
objects = "primitives"
object_ids = ["{SLEEPY}", "{AWAKE}"]  # round robin: attempts 0 and 2 are about the sleepy one
[execution]
policy_timeout_s = 0.5
"""
HANG_S = 30.0  # how long the sleeper sleeps: 60 times the limit
# the oracle, except that it hangs (far past the limit) whenever the target is SLEEPY; the load check's probe
# box is another object, so the policy loads
SLEEPER = f"""
import time

from graspsim_policies.baselines import OraclePolicy


class Sleeper(OraclePolicy):
    def predict(self, obs):
        if obs.meta["ground_truth"]["object_id"] == "{SLEEPY}":
            try:
                time.sleep({HANG_S})
            except Exception:  # a policy's own handler must not swallow the time limit
                pass
        return super().predict(obs)


def make_policy():
    return Sleeper()
"""


def _sleep_then(seconds: float) -> str:
    time.sleep(seconds)
    return "done"


def test_the_alarm_stops_a_hung_call_in_the_main_thread():
    previous = signal.getsignal(signal.SIGALRM)
    with pytest.raises(PolicyTimeout):
        call_with_time_limit(_sleep_then, 30.0, 0.2)
    assert signal.getsignal(signal.SIGALRM) is previous and signal.getitimer(signal.ITIMER_REAL)[0] == 0.0
    assert call_with_time_limit(_sleep_then, 0.0, 5.0) == "done"
    with pytest.raises(ZeroDivisionError):
        call_with_time_limit(lambda x: 1 / x, 0, 5.0)


def test_the_watchdog_gives_up_on_a_hung_call_in_another_thread():
    outcomes: list[object] = []

    def in_thread() -> None:
        for seconds in (30.0, 0.0):
            try:
                outcomes.append(call_with_time_limit(_sleep_then, seconds, 0.2))
            except PolicyTimeout as exc:
                outcomes.append(exc)

    thread = threading.Thread(target=in_thread)
    thread.start()
    thread.join(20.0)
    assert not thread.is_alive()
    assert isinstance(outcomes[0], PolicyTimeout) and outcomes[1] == "done"


@pytest.fixture
def hanging_run(tmp_path: Path):
    (tmp_path / "sleeper.py").write_text(SLEEPER)
    protocol = load_protocol(_write(tmp_path / "hang.toml", PROTOCOL))

    def run(workers: int, policy: str = str(tmp_path / "sleeper.py") + ":make_policy") -> dict[int, dict]:
        out = tmp_path / f"run-{workers}-{Path(policy).stem}"
        summary = run_protocol(protocol.request(PolicyRef(policy)), out, workers=workers)
        assert summary["attempts"] == 4  # the run went on after each hang
        return read_journal(out / "attempts.jsonl")

    return run


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _check(records: dict[int, dict], oracle: dict[int, dict]) -> None:
    for index in (0, 2):  # the sleepy object's attempts
        record = records[index]
        assert record["outcome"]["category"] == "policy_error", record["outcome"]
        assert record["outcome"]["measurements"]["policy_timeout_s"] == 0.5
        assert record["error"] == "policy.predict took longer than 0.5 s"
        assert record["timings"]["policy"] < HANG_S  # cut off, not slept through (a bound of logic, not of speed)
    for index in (1, 3):  # unaffected: exactly the oracle's attempts
        assert records[index]["outcome"] == oracle[index]["outcome"] and records[index]["error"] is None


@pytest.mark.slow  # two runs of four attempts
def test_a_hung_policy_is_a_policy_error_and_the_run_goes_on(hanging_run):
    _check(hanging_run(1), hanging_run(1, "oracle"))


@pytest.mark.slow
def test_the_limit_holds_in_pool_workers(hanging_run):
    _check(hanging_run(2), hanging_run(1, "oracle"))
