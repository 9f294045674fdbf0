"""An attempt's outcome does not depend on torch's thread count.  A network's outputs move in their last bits
with the intra-op thread count, and that moved a contact force: GG-CNN2's household30 attempt 1 hit the protective
stop at 172.3 N with torch's default two threads and at 171.4 N on one (a pool worker's), so `graspsim show` and
`report` did not reproduce the journal.  Predictions now run on one thread (graspsim.time_limit.one_torch_thread)."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from graspsim.config import AttemptConfig, SceneConfig  # noqa: E402
from graspsim.policy import PolicyRef, load_policy  # noqa: E402
from graspsim.protocol.attempt import run_attempt  # noqa: E402
from graspsim.protocol.rig import Rig  # noqa: E402
from graspsim.time_limit import one_torch_thread  # noqa: E402


def _record_without_timings(rig: Rig, policy, index: int) -> dict:
    record = json.loads(json.dumps(run_attempt(rig, policy, 0, index)))
    record.pop("timings")
    return record


@pytest.mark.slow
def test_an_attempt_ends_the_same_on_one_torch_thread_or_two():
    rig = Rig(AttemptConfig(scene=SceneConfig(objects="household30")))
    policy = load_policy(PolicyRef("ggcnn2"))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        on_two = _record_without_timings(rig, policy, 1)
        assert torch.get_num_threads() == 2  # restored after the prediction
        torch.set_num_threads(1)
        on_one = _record_without_timings(rig, policy, 1)
    finally:
        torch.set_num_threads(before)
    assert on_two == on_one


def test_one_torch_thread_restores_the_count():
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with one_torch_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
