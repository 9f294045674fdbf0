"""graspsim from Python (a notebook, a script): run a protocol with a policy, get its records and its summary.

    from graspsim import api

    result = api.run("ggcnn", protocol="ci-gate", attempts=10, out="runs/notebook")
    print(result)            # RunResult(ggcnn, protocol ci-gate: 9/10 = 90.0 %, out runs/notebook)
    print(result.table())    # the table `graspsim run` prints

It is `graspsim run` without the command line: the same run directory (run.json, attempts.jsonl, summary.json),
the same records for attempt (seed, index) whatever the workers, and the same resume.  Call it again with the
same `out` and it picks up where it stopped, or grows to more `attempts`; another run's folder is refused
naming what differs.  The policy is a registered name, 'file.py:factory', 'module:factory' or a network file
(then `workers` processes each load their own), or a policy object built here (anything with
`predict(obs)`), which runs in this process.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError, SpecError
from graspsim.policy import PolicyRef
from graspsim.records import ATTEMPTS_FILE, read_journal

SOURCE = "graspsim.api.run"  # how a refused argument names where it came from
DEFAULT_ATTEMPTS = 200  # a run from a config alone, as `graspsim run` runs one


@dataclass(frozen=True)
class RunResult:
    """A finished run: its summary (summary.json), its records in index order (attempts.jsonl's lines), and the
    run directory they are in."""

    summary: dict[str, Any]
    records: list[dict[str, Any]]
    out: Path

    @property
    def successes(self) -> int:
        return sum(1 for record in self.records if record["outcome"]["success"])

    @property
    def success_rate(self) -> float:
        return self.successes / len(self.records) if self.records else 0.0

    def outcomes(self) -> dict[str, int]:
        """How many attempts ended in each outcome category."""
        return dict(Counter(record["outcome"]["category"] for record in self.records))

    def table(self) -> str:
        """The result table `graspsim run` prints."""
        from graspsim.report.summary import format_table

        return format_table(self.summary)

    def __repr__(self) -> str:
        protocol = self.summary.get("protocol")
        name = protocol.get("name") if isinstance(protocol, Mapping) else protocol
        policy = self.summary.get("policy", "?")
        rate = f"{self.successes}/{len(self.records)} = {100 * self.success_rate:.1f} %"
        return f"RunResult({policy}, protocol {name}: {rate}, out {self.out})"


def run(
    policy: Any,
    protocol: Any = None,
    *,
    config: AttemptConfig | None = None,
    attempts: int | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    policy_args: Mapping[str, Any] | None = None,
    backend: Any = None,
    progress: bool = False,
) -> RunResult:
    """Run (or resume, or grow) a protocol with `policy` into `out`; returns its records and summary.

    protocol: a shipped protocol's name ("ci-gate", "lahnet-lowlight", ...), a protocol file, or a loaded
    graspsim.protocol.protocol_file.Protocol; or leave it out and give `config` (an AttemptConfig; default:
    AttemptConfig(), graspsim run's defaults).  attempts, seed: the protocol's unless given (a config alone: 200
    and 0).  out: the run directory (default: a new temporary folder, in result.out).  workers: processes
    running attempts, for a policy given by name; a policy object runs in this process.  backend: a
    graspsim.protocol Backend (a RayBackend, say) instead of the local pool.  progress: a progress bar."""
    from graspsim.protocol.runner import run_protocol

    _refuse_in_a_starting_worker()
    ref = _policy_ref(policy, policy_args, workers, backend)
    request = _request(ref, protocol, config, attempts, seed)
    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="graspsim-run-"))
    bar = _progress(request.attempts) if progress else None
    try:
        summary = run_protocol(
            request,
            folder,
            workers=max(1, min(workers, request.attempts)),
            on_record=(lambda _: bar.update(1)) if bar is not None else None,
            backend=backend,
        )
    finally:
        if bar is not None:
            bar.close()
    journal = read_journal(folder / ATTEMPTS_FILE)
    records = [journal[i] for i in sorted(journal) if i < request.attempts]
    return RunResult(summary, records, folder)


def _policy_ref(policy: Any, policy_args: Mapping[str, Any] | None, workers: int, backend: Any) -> PolicyRef:
    """The PolicyRef for a spec, a PolicyRef or a policy object (kept as its `instance`, named by its class)."""
    args = tuple(sorted((policy_args or {}).items()))
    if isinstance(policy, PolicyRef):
        return PolicyRef(policy.spec, policy.args + args, policy.instance)
    if isinstance(policy, (str, Path)):
        return PolicyRef(str(policy), args)
    if not callable(getattr(policy, "predict", None)):
        raise PolicyError(
            f"{SOURCE}: policy {type(policy).__name__} has no predict(obs); give a policy object, a registered "
            "name, 'file.py:factory', 'module:factory' or a network file"
        )
    if args:
        raise SpecError(SOURCE, "policy_args", dict(args), "a policy object is built already: give it its arguments")
    if workers > 1 or backend is not None:
        where = f"workers={workers}" if workers > 1 else "a backend"
        raise SpecError(
            SOURCE,
            "workers" if workers > 1 else "backend",
            workers if workers > 1 else type(backend).__name__,
            f"a policy object runs in this process only, not with {where}; give the policy as a name, "
            "'file.py:factory' or 'module:factory' for each worker to build its own",
        )
    kind = type(policy)
    return PolicyRef(f"{kind.__module__}:{kind.__qualname__}", (), policy)


def _request(ref: PolicyRef, protocol: Any, config: AttemptConfig | None, attempts: int | None, seed: int | None):
    """The RunRequest: the protocol's (with seed laid over it) or the config's."""
    from graspsim.protocol.protocol_file import Protocol, load_protocol
    from graspsim.protocol.request import RunRequest

    if protocol is not None and config is not None:
        raise SpecError(SOURCE, "config", "an AttemptConfig", "give a protocol or a config, not both")
    if protocol is None:
        chosen = config if config is not None else AttemptConfig()
        if not isinstance(chosen, AttemptConfig):
            raise SpecError(SOURCE, "config", type(chosen).__name__, "must be a graspsim.config.AttemptConfig")
        count = DEFAULT_ATTEMPTS if attempts is None else attempts
        return RunRequest(chosen, ref, count, 0 if seed is None else seed)
    loaded = protocol if isinstance(protocol, Protocol) else load_protocol(protocol, flag="protocol")
    if seed is not None:
        loaded = loaded.with_overrides({"seed": seed}, SOURCE)
    return loaded.request(ref, attempts)


def _refuse_in_a_starting_worker() -> None:
    """A spawned worker imports the script that started it: a script whose run is not under
    `if __name__ == "__main__":` would start a run in every worker.  Said once, in that worker's words."""
    import multiprocessing

    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise SpecError(
            SOURCE,
            "workers",
            "a worker process",
            'a script that runs with workers > 1 must call graspsim.api.run under `if __name__ == "__main__":` '
            "(each worker imports the script as it starts)",
        )


def _progress(total: int) -> Any:
    from graspsim.progress import progress_bar

    return progress_bar(total, False, "attempt", mininterval=0.5)


__all__ = ["RunResult", "run"]
