"""Joining a Ray cluster and placing graspsim's actors on it (--backend ray; docs/cluster.md).

Ray is an optional extra (`pip install 'graspsim[ray]'`): nothing here imports it until a command asks for the
Ray backend, and without it that command says how to install it.  This module holds what every Ray use shares:
the settings (`RaySettings`, from the command line), the connection (`connect`: the cluster at an address, or a
Ray started on this machine), each actor's resources (`actor_options`: the flags, else the policy's registry
entry, else one CPU), how many actors fit, the actors' common start-up, and a bounded map of tasks that are not
attempts (a dataset's scenes) over actors that each keep what they built.  The attempts' backend, with its rule
for an actor's death, is graspsim.protocol.ray_backend.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from graspsim.errors import GraspsimError
from graspsim.protocol.worker_pool import WorkerError, failure_outside_attempts
from graspsim.protocol.worker_process import prepare_worker_process

RAY_MISSING = (
    "--backend ray needs Ray, an optional extra that is not installed here: pip install 'graspsim[ray]' "
    "(or pip install 'ray>=2.10'); --backend local runs on this machine without it"
)
WINDOW = 2  # tasks queued per actor: the next one is waiting when the last ends, and a death touches few


@dataclass(frozen=True)
class RaySettings:
    """How attempts go to a Ray cluster.  address: a cluster's ("auto", "HOST:PORT", "ray://HOST:10001"); None
    joins the cluster RAY_ADDRESS or `ray start` on this machine names, else starts Ray here.  actors: how many
    (None: as many as the cluster's CPUs hold at `cpus` each).  cpus, gpus, memory_mb: each actor's share (None:
    the policy entry's `resources`, else 1 CPU, no GPU, no memory reservation)."""

    address: str | None = None
    actors: int | None = None
    cpus: float | None = None
    gpus: float | None = None
    memory_mb: int | None = None
    window: int = WINDOW


def import_ray() -> Any:
    """The ray module, or a GraspsimError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise GraspsimError(RAY_MISSING) from None
    return ray


_INITIALISED: list[bool] = []  # [True] while this process is joined through connect() (disconnect() leaves)


def connect(settings: RaySettings) -> Any:
    """ray, initialised: the cluster at settings.address, or the one this machine's environment names, or a Ray
    started here.  Actors render headless (MUJOCO_GL) whatever the node's environment says."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    options: dict[str, Any] = {
        "address": settings.address,
        "logging_level": logging.WARNING,
        "runtime_env": {"env_vars": env},
    }
    joining = settings.address is not None or "RAY_ADDRESS" in os.environ
    try:
        ray.init(**options, **({} if joining else {"include_dashboard": False}))
    except ConnectionError as exc:
        raise GraspsimError(
            f"--ray-address {settings.address!r}: no Ray cluster answered there ({exc}); start one with "
            "`ray start --head` (docs/cluster.md) or leave --ray-address out to run Ray on this machine"
        ) from None
    except ValueError:  # a local `ray start` cluster was found after all: the dashboard is its business
        ray.init(**options)
    _INITIALISED[:] = [True]
    return ray


def disconnect() -> None:
    """Leave the cluster connect() joined (a Ray it started here stops with it; a cluster goes on); a Ray its
    caller initialised (a notebook's, a test's) is left as it was."""
    ray = sys.modules.get("ray")
    if _INITIALISED and ray is not None and ray.is_initialized():
        ray.shutdown()
    _INITIALISED.clear()


def entry_resources(policy_spec: str) -> Mapping[str, float]:
    """The registered policy's `resources` ({} for a file, a module:factory or a network file)."""
    from graspsim.registry import registered_policies  # found only for a registered name, as load_policy does

    entry = registered_policies().get(policy_spec)
    return dict(getattr(entry, "resources", {}) or {}) if entry is not None else {}


def actor_options(settings: RaySettings, resources: Mapping[str, float], memory_mb: int | None = None) -> dict:
    """Ray's options for one actor: the flags' share, else the entry's, else 1 CPU; memory (MB) reserves that
    much of a node (Ray's scheduler; not an address-space cap).  No restarts: a dead actor's attempts are the
    backend's to re-run, by its rule."""
    cpus = settings.cpus if settings.cpus is not None else float(resources.get("num_cpus", 1))
    gpus = settings.gpus if settings.gpus is not None else float(resources.get("num_gpus", 0))
    memory = settings.memory_mb or memory_mb or resources.get("memory_mb")
    options: dict[str, Any] = {"num_cpus": cpus, "num_gpus": gpus, "max_restarts": 0, "max_task_retries": 0}
    if memory:
        options["memory"] = int(memory) << 20
    return options


def actor_count(ray: Any, settings: RaySettings, options: Mapping[str, Any], tasks: int | None) -> int:
    """How many actors: settings.actors, else as many as the cluster's free CPUs (and GPUs) hold, or its whole
    share where others' actors hold them all now; never more than the tasks, and never more than the whole
    cluster holds (an actor that fits nowhere would wait for ever)."""
    total = ray.cluster_resources()
    most, free = _fitting(total, options), _fitting(ray.available_resources(), options)
    if most < 1:
        raise GraspsimError(
            f"the Ray cluster has {total.get('CPU', 0):g} CPUs and {total.get('GPU', 0):g} GPUs: not enough for one "
            f"actor of {options.get('num_cpus'):g} CPUs and {options.get('num_gpus'):g} GPUs (--ray-cpus, --ray-gpus)"
        )
    wanted = settings.actors or (free if free >= 1 else most)
    if wanted > most:
        raise GraspsimError(
            f"--ray-actors {wanted}: the Ray cluster holds {most} actors of {options.get('num_cpus'):g} CPUs and "
            f"{options.get('num_gpus'):g} GPUs ({total.get('CPU', 0):g} CPUs, {total.get('GPU', 0):g} GPUs in all); "
            "ask for fewer, or add nodes"
        )
    return max(1, min(wanted, tasks)) if tasks else max(1, wanted)


def _fitting(resources: Mapping[str, float], options: Mapping[str, Any]) -> int:
    """How many actors of `options`' share `resources` hold."""
    fits = []
    for key, name in (("num_cpus", "CPU"), ("num_gpus", "GPU")):
        share = float(options.get(key) or 0)
        if share > 0:
            fits.append(int(resources.get(name, 0) // share))
    return min(fits) if fits else int(resources.get("CPU", 1))


def start_actor_process(threads: int, cwd: str) -> None:
    """What each actor does first, as a spawned worker does: render headless and take its share of the cores;
    and work in the driver's folder where this node has it (a relative policy file or object set then means
    what it meant there)."""
    prepare_worker_process(max(1, threads))
    if os.path.isdir(cwd):
        os.chdir(cwd)


def where_am_i() -> tuple[str, str, int]:
    """(Ray node id, host, pid) of this process: an actor's answer to `where`."""
    ray = sys.modules["ray"]
    return ray.get_runtime_context().get_node_id(), socket.gethostname(), os.getpid()


def actor_failure(error: BaseException) -> BaseException:
    """A task that failed without its actor's death: graspsim's own errors and an interrupt as they are, anything
    else as one sentence."""
    cause = getattr(error, "cause", None)  # Ray's RayTaskError wraps the task's own exception
    return failure_outside_attempts(cause if isinstance(cause, BaseException) else error, "a Ray actor")


def death_detail(error: BaseException) -> str:
    """What Ray says of an actor's death, in one clause: its "Worker exit detail", or the error's first line."""
    text = str(error)
    marker = "Worker exit detail: "
    if marker in text:
        return text.split(marker, 1)[1].split(". ", 1)[0].strip().rstrip(".")
    if "creation task" in text:
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        return f"its start-up failed ({lines[-1]})" if lines else "its start-up failed"
    return text.strip().splitlines()[0] if text.strip() else type(error).__name__


class _TaskActor:
    """An actor that builds its state once (state_of(*args)) and applies tasks to it: a dataset's labeller."""

    def __init__(self, threads: int, cwd: str, state_of: Callable[..., Any], args: tuple[Any, ...]) -> None:
        start_actor_process(threads, cwd)
        self.state = state_of(*args)

    def apply(self, fn: Callable[..., Any], *args: Any) -> Any:
        return fn(self.state, *args)


def task_results(
    settings: RaySettings,
    state_of: Callable[..., Any],
    state_args: tuple[Any, ...],
    fn: Callable[..., Any],
    items: Iterable[Any],
    count: int | None = None,
) -> Iterator[Any]:
    """fn(state, item) for each item, on Ray actors that each build state_of(*state_args) once; results in the
    order they finish, at most `window` per actor in flight.  For tasks that are not attempts: an actor's
    death ends the command with one sentence (WorkerError), and the command resumes from what it has written,
    as a local pool's death does (graspsim.protocol.worker_pool.windowed_results)."""
    ray = connect(settings)
    options = actor_options(settings, {})
    actors = [
        ray.remote(_TaskActor)
        .options(**options)
        .remote(max(1, int(options["num_cpus"])), os.getcwd(), state_of, state_args)
        for _ in range(actor_count(ray, settings, options, count))
    ]
    queue = iter(items)
    load = {index: 0 for index in range(len(actors))}
    running: dict[Any, int] = {}
    try:
        while True:
            while len(running) < settings.window * len(actors):
                item = next(queue, None)
                if item is None:
                    break
                slot = min(load, key=load.__getitem__)
                running[actors[slot].apply.remote(fn, item)] = slot
                load[slot] += 1
            if not running:
                return
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                load[running.pop(ref)] -= 1
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayActorError as exc:
                    raise WorkerError(
                        f"a Ray actor died ({death_detail(exc)}); what finished is kept: run the same command "
                        "again to go on"
                    ) from None
                except Exception as exc:  # the task's own exception, as Ray re-raises it
                    raise actor_failure(exc) from None
                yield result
    finally:
        for actor in actors:
            ray.kill(actor)


__all__ = [
    "RAY_MISSING",
    "RaySettings",
    "actor_count",
    "actor_failure",
    "actor_options",
    "connect",
    "death_detail",
    "disconnect",
    "entry_resources",
    "import_ray",
    "start_actor_process",
    "task_results",
    "where_am_i",
]
