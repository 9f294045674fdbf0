"""This repository's own physical gate: the shipped GG-CNN (graspsim/assets/weights/ggcnn.pt) must still grasp as the
committed baseline says it did, on the 40 attempts of graspsim/assets/protocols/ci-gate.toml (docs/ci.md).

It runs inside `make test` (so `.ci/run` runs it) through graspsim's own pytest plugin, as a user's CI would.
tests/test_check.py checks the unchanged network on these same 40 attempts (conftest's `gate`): where it ran
first in the session, its finished run is reused here (`out=`) rather than run twice.  The baseline was made on
one machine: what is asserted is what `graspsim check` decides (the paired test), not that every outcome is
bit-identical (the explanation reports how many are).
When a change to the physics, the scene or the network is meant to change the outcomes, make the baseline again
(and say why in the commit):

    graspsim check --protocol graspsim/assets/protocols/ci-gate.toml --policy ggcnn \
        --baseline tests/baselines/ci-gate-ggcnn.json --update-baseline
"""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_the_shipped_ggcnn_still_grasps(graspsim_check, gate):
    out = gate.runs / "unchanged"  # test_check.py's run of the same request, where it ran
    # min_rate 0.7: the baseline lifts 34 of 40 (85 %); below 70 % the network is broken whatever the test says
    result = graspsim_check(
        policy="ggcnn", protocol=gate.protocol, baseline=gate.baseline, min_rate=gate.min_rate, out=out
    )
    print(result.explanation())  # shown with -rA or -s: the rates, the test, how many outcomes were bit-identical
    assert result.paired, result.explanation()  # the committed baseline is this protocol's
