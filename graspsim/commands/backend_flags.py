"""--backend local|ray and the Ray flags, shared by run, sweep, sensitivity, check and dataset generate.

`--backend local` (the default) is the process pool `--workers` sizes; `--backend ray` sends attempts (or a
dataset's scenes) to Ray actors on the cluster `--ray-address` names, or on a Ray started on this machine
(docs/cluster.md).  A Ray flag without `--backend ray` is refused, since it would be ignored.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from graspsim import validate
from graspsim.commands.flags import count_arg, flag_type, non_negative_float_arg, positive_float_arg
from graspsim.errors import SpecError

BACKENDS = ("local", "ray")
RAY_FLAGS = {  # dest -> the flag, for the refusal of a Ray flag under --backend local
    "ray_address": "--ray-address",
    "ray_actors": "--ray-actors",
    "ray_cpus": "--ray-cpus",
    "ray_gpus": "--ray-gpus",
    "ray_memory_mb": "--ray-memory-mb",
}
memory_mb_arg = flag_type(int, validate.whole_number(1), "a whole number")


def add_backend_flags(parser: argparse.ArgumentParser, what: str = "attempts") -> None:
    """The backend flags, in their own group of `parser`'s help."""
    group = parser.add_argument_group("where the work runs")
    group.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help=f"local: {what} in --workers processes here; ray: {what} on Ray actors (pip install 'graspsim[ray]'; "
        "docs/cluster.md); the records are the same",
    )
    group.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="the Ray cluster to join (auto, HOST:6379, ray://HOST:10001); default: the one RAY_ADDRESS or "
        "`ray start` on this machine names, else a Ray started here for this command",
    )
    group.add_argument(
        "--ray-actors",
        type=count_arg,
        default=None,
        metavar="N",
        help="actors, each keeping a scene and the policy (default: as many as the cluster's free CPUs hold)",
    )
    group.add_argument(
        "--ray-cpus",
        type=positive_float_arg,
        default=None,
        metavar="C",
        help="CPUs per actor (default: the policy entry's, else 1)",
    )
    group.add_argument(
        "--ray-gpus",
        type=non_negative_float_arg,
        default=None,
        metavar="G",
        help="GPUs per actor (default: the policy entry's, else 0)",
    )
    group.add_argument(
        "--ray-memory-mb",
        type=memory_mb_arg,
        default=None,
        metavar="MB",
        help="memory each actor reserves on its node (Ray's scheduler; default: --worker-memory-mb, else none)",
    )


def ray_settings(args: argparse.Namespace) -> Any:
    """The RaySettings the flags ask for, or None under --backend local (where a Ray flag is refused)."""
    if getattr(args, "backend", "local") != "ray":
        given = [(flag, getattr(args, dest, None)) for dest, flag in RAY_FLAGS.items()]
        for flag, value in given:
            if value is not None:
                raise SpecError("command line", flag, value, "needs --backend ray")
        return None
    from graspsim.protocol.ray_cluster import RaySettings, import_ray

    import_ray()  # without Ray installed, say how before any work
    return RaySettings(
        address=args.ray_address,
        actors=args.ray_actors,
        cpus=args.ray_cpus,
        gpus=args.ray_gpus,
        memory_mb=args.ray_memory_mb,
    )


@contextmanager
def chosen_backend(settings: Any) -> Iterator[Any]:
    """The Backend ray_settings' answer chooses (a RayBackend, closed after), or None for the local default."""
    if settings is None:
        yield None
        return
    from graspsim.protocol.ray_backend import RayBackend

    backend = RayBackend(settings)
    try:
        yield backend
    finally:
        backend.close()


__all__ = ["BACKENDS", "RAY_FLAGS", "add_backend_flags", "chosen_backend", "ray_settings"]
