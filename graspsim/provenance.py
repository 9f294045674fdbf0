"""What machine and library versions made a run's (or a baseline's) outcomes, and what differs between two.

An attempt is bit-deterministic on one machine under one set of versions (DESIGN.md section 5), but another
MuJoCo, torch or numpy build, another IK solver, or a CPU with other instruction-set flags may flip a few
outcomes.  So run.json, summary.json and baselines record `machine()`, and a resume, `graspsim compare` and
`graspsim check` name what differs (`machine_differences`), so a flip the machine made is not blamed on a change.
Standard library only: the journal, the report and the check all import it.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import platform
from pathlib import Path
from typing import Any

# distributions whose version can change an outcome: the physics, the network's arithmetic and the noise draws,
# the IK and its QP solver, the MJCF assembly, the image processing, the meshes' convex decomposition, the filters
OUTCOME_PACKAGES = (
    "graspsim",
    "mujoco",
    "torch",
    "numpy",
    "mink",
    "daqp",
    "dm-control",
    "opencv-python-headless",
    "trimesh",
    "coacd",
    "scipy",
)
_SHOWN_FLAGS = 6
# the CPU flags that choose arithmetic: vector widths and fused multiply-add pick torch's, numpy's, OpenBLAS's and
# libm's kernels; the rest (virtualisation, security, cache hints) change no result
ARITHMETIC_FLAG_PREFIXES = ("sse", "ssse", "avx", "fma", "f16c", "amx", "bmi", "adx", "vaes", "vpclmul", "gfni")


def package_version(package: str) -> str | None:
    """An installed distribution's version from its metadata (without importing it: torch takes seconds), None
    where it is not installed."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpuinfo() -> dict[str, str]:
    """The first CPU's fields of /proc/cpuinfo (Linux); none where the file is missing."""
    fields: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo; where it has none, platform's words for the processor (or, last,
    the machine type): never empty, for a line a person reads (graspsim bench)."""
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


def _cpu() -> dict[str, Any]:
    """The CPU's model name and flags from /proc/cpuinfo (Linux); where the file is missing, platform's words."""
    fields = _cpuinfo()
    flags = sorted(fields["flags"].split()) if "flags" in fields else None
    return {"model": fields.get("model name") or platform.processor() or None, "flags": flags}


def machine() -> dict[str, Any]:
    """Where outcomes are made now: the versions of OUTCOME_PACKAGES (None where absent), Python, the platform,
    the CPU's model and flags."""
    return {
        "versions": {name: package_version(name) for name in OUTCOME_PACKAGES},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": _cpu(),
    }


def _shown(version: Any) -> str:
    return "absent" if version is None else str(version)


def _flags_text(only_there: list[str], only_here: list[str], there: str, now: str) -> str:
    parts = []
    for flags, side in ((only_there, there), (only_here, now)):
        if flags:
            more = f" +{len(flags) - _SHOWN_FLAGS} more" if len(flags) > _SHOWN_FLAGS else ""
            parts.append(f"{' '.join(flags[:_SHOWN_FLAGS])}{more} {side} only")
    return "CPU flags " + ", ".join(parts)


def machine_differences(
    made: dict[str, Any], here: dict[str, Any], there: str = "in the baseline", now: str = "here"
) -> list[str]:
    """What differs between two machine records, a few words each ("mujoco 3.3.0 in the baseline, 3.3.5 here";
    `there` and `now` name the two sides).  Only what both records hold is compared, so an older record with
    fewer packages (or none of Python or the flags) differs in nothing it lacks; the platform string (a kernel
    update) is not one; of the CPU's flags only ARITHMETIC_FLAG_PREFIXES count, and the model name counts where
    those agree (OpenBLAS picks its kernels by the model: Zen and Skylake take different ones)."""
    notes = []
    versions_made, versions_here = made.get("versions") or {}, here.get("versions") or {}
    for name, version in versions_made.items():
        if name in versions_here and versions_here[name] != version:
            notes.append(f"{name} {_shown(version)} {there}, {_shown(versions_here[name])} {now}")
    if made.get("python") and here.get("python") and made["python"] != here["python"]:
        notes.append(f"Python {made['python']} {there}, {here['python']} {now}")
    flags_made, flags_here = (made.get("cpu") or {}).get("flags"), (here.get("cpu") or {}).get("flags")
    flags_made, flags_here = _arithmetic(flags_made), _arithmetic(flags_here)
    if flags_made is not None and flags_here is not None and flags_made != flags_here:
        only_there, only_here = sorted(flags_made - flags_here), sorted(flags_here - flags_made)
        notes.append(_flags_text(only_there, only_here, there, now))
    else:
        model_made, model_here = (made.get("cpu") or {}).get("model"), (here.get("cpu") or {}).get("model")
        if model_made and model_here and model_made != model_here:
            notes.append(f"CPU {model_made} {there}, {model_here} {now}")
    return notes


def _arithmetic(flags: list[str] | None) -> set[str] | None:
    return None if flags is None else {flag for flag in flags if flag.startswith(ARITHMETIC_FLAG_PREFIXES)}


def resume_note(path: str | Path, differences: list[str]) -> str:
    """The one line a resume prints when the run was started under another machine (`differences` from
    machine_differences(started, here, "there", "here"))."""
    return (
        f"graspsim: note: {path} was started with other versions or CPU flags ({'; '.join(differences)}): "
        "the attempts run now may end differently from an uninterrupted run's"
    )


__all__ = ["OUTCOME_PACKAGES", "cpu_model", "machine", "machine_differences", "package_version", "resume_note"]
