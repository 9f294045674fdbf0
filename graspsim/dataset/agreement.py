"""How often the floating gripper's label is the full arm's verdict on the same grasp.

A dataset's labels come from trials of the gripper alone on a servo carriage (graspsim.dataset.floating); the
benchmark scores the arm.  The labels are only worth training on if the two agree, so this re-executes a sample
of labelled grasps on the arm: scene i is laid out again exactly as the generator laid it out,
Rig(config).reset(seed, i), the arm executes the label's world pose (the executor plans the approach, descent,
close, lift and hold) and graspsim.scoring.judge gives its verdict.  Every grasp gets a fresh reset, since a
trial moves the object.

The sample is balanced between the labels' positives and negatives (half each, the rest filled from the other
where one side is short), drawn from a seed, so the agreement on positives and on negatives are both measured
with about the same precision.
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.control.trace import PhaseTimer
from graspsim.dataset.store import Dataset
from graspsim.grasp import GraspPose
from graspsim.report.summary import wilson_interval
from graspsim.scoring import judge

LAYOUT_TOLERANCE_M = 1e-3  # an object laid out again further than this from its label is not the labelled scene
EXAMPLES_PER_KIND = 5  # disagreements listed per (floating, arm) category pair
Task = tuple[int, dict[str, Any], list[int]]  # (scene, its labels, the chosen grasp indices)


def choose_grasps(dataset: Dataset, grasps: int, seed: int = 0) -> list[tuple[int, int]]:
    """Up to `grasps` (scene, grasp index) pairs, half labelled positive and half negative where there are
    enough (a short side is filled from the other), drawn from `seed`; sorted by scene."""
    positives: list[tuple[int, int]] = []
    negatives: list[tuple[int, int]] = []
    for scene in dataset.scenes():
        for k, grasp in enumerate(dataset.labels(scene)["grasps"]):
            (positives if grasp["success"] else negatives).append((scene, k))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
    positives = [positives[i] for i in rng.permutation(len(positives))]
    negatives = [negatives[i] for i in rng.permutation(len(negatives))]
    half = grasps // 2
    n_pos = min(len(positives), max(half + grasps % 2, grasps - len(negatives)))
    n_neg = min(len(negatives), grasps - n_pos)
    return sorted(positives[:n_pos] + negatives[:n_neg])


def label_pose(grasp: dict[str, Any], config: AttemptConfig) -> GraspPose:
    """The world grasp a label's trial executed, with the configured approach height."""
    return GraspPose.from_dict(grasp["pose"], approach_height_m=config.execution.approach_height_m)


class ArmJudge:
    """A Rig built once; `verdicts` re-executes a scene's chosen grasps on the arm, one fresh layout each."""

    def __init__(self, config: AttemptConfig, seed: int) -> None:
        from graspsim.protocol.rig import Rig

        self.config = config
        self.seed = seed
        self.rig = Rig(config)

    def layout_error(self, labels: dict[str, Any]) -> float:
        """The largest distance between an object laid out now and where the labels say it lay (metres)."""
        scene = self.rig.scene
        worst = 0.0
        for obj in labels["objects"]:
            position, _ = scene.object_pose(scene.object_index(obj["object_id"]))
            worst = max(worst, float(np.linalg.norm(position - np.asarray(obj["position"], dtype=float))))
        return worst

    def _aim_at(self, grasp: dict[str, Any], families: dict[str, str]) -> bool:
        """Make the grasped object the scored target (a pile's grasp may be on another object than the scene's
        target); False where it cannot be."""
        scene = self.rig.scene
        if scene.target.id == grasp["object_id"]:
            return True
        scene.retarget_to_class_under(families[grasp["object_id"]], np.asarray(grasp["pose"]["position"]))
        return scene.target.id == grasp["object_id"]

    def verdict(self, scene_index: int, labels: dict[str, Any], k: int) -> dict[str, Any]:
        grasp = labels["grasps"][k]
        families = {o["object_id"]: o["family"] for o in labels["objects"]}
        row: dict[str, Any] = {
            "scene": scene_index,
            "grasp": k,
            "object_id": grasp["object_id"],
            "family": families.get(grasp["object_id"], "?"),
            "kind": grasp.get("kind", "?"),
            "floating": {"success": bool(grasp["success"]), "category": grasp["category"], "reason": grasp["reason"]},
        }
        t0 = time.perf_counter()
        try:
            self.rig.reset(self.seed, scene_index)
            row["layout_error_m"] = round(self.layout_error(labels), 7)
            if not self._aim_at(grasp, families):
                row["arm"] = {"success": None, "category": "error", "error": "the grasped object cannot be targeted"}
            else:
                pose = label_pose(grasp, self.config)
                outcome = judge(self.rig.executor.execute(pose, PhaseTimer(), push=self.rig.push), self.config.scoring)
                row["arm"] = {"success": outcome.success, "category": outcome.category}
        except Exception as exc:  # one grasp's failure is reported in its row, not the end of the measurement
            row["arm"] = {"success": None, "category": "error", "error": f"{type(exc).__name__}: {exc}"}
        row["seconds"] = round(time.perf_counter() - t0, 4)
        return row

    def verdicts(self, task: Task) -> list[dict[str, Any]]:
        scene_index, labels, chosen = task
        return [self.verdict(scene_index, labels, k) for k in chosen]


_JUDGE: ArmJudge | None = None


def _init_worker(config: AttemptConfig, seed: int, threads: int) -> None:
    global _JUDGE
    from graspsim.protocol.backends import prepare_worker_process

    prepare_worker_process(threads)
    _JUDGE = ArmJudge(config, seed)


def _verdicts_in_worker(task: Task) -> list[dict[str, Any]]:
    assert _JUDGE is not None, "worker not initialised"
    return _JUDGE.verdicts(task)


def _results(config: AttemptConfig, seed: int, tasks: list[Task], workers: int) -> Iterator[list[dict[str, Any]]]:
    """Each scene's rows as they finish: in this process for one worker, else in spawned processes."""
    if workers <= 1 or len(tasks) <= 1:
        arm = ArmJudge(config, seed)
        for task in tasks:
            yield arm.verdicts(task)
        return
    from graspsim.protocol.backends import spawn_pool, windowed_results

    with spawn_pool(workers, _init_worker, config, seed) as pool:
        yield from windowed_results(
            lambda i: pool.submit(_verdicts_in_worker, tasks[i]), range(len(tasks)), 2 * workers
        )


def _rate(agree: int, n: int) -> dict[str, Any]:
    low, high = wilson_interval(agree, n)
    return {
        "agree": agree,
        "grasps": n,
        "rate": round(agree / n, 6) if n else None,
        "ci95": [round(low, 6), round(high, 6)],
    }


def _counts(row: dict[str, Any]) -> bool:
    """Whether a row's arm verdict counts: executed without error, on the labelled layout."""
    return row["arm"]["category"] != "error" and row.get("layout_error_m", np.inf) <= LAYOUT_TOLERANCE_M


def _disagreements(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Where the labels and the arm differ: by object family, by grasp kind, by category pair, with examples."""
    by_family: dict[str, Counter[str]] = defaultdict(Counter)
    by_kind: dict[str, Counter[str]] = defaultdict(Counter)
    pairs: Counter[str] = Counter()
    examples: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        differ = r["floating"]["success"] != r["arm"]["success"]
        for table, key in ((by_family, r["family"]), (by_kind, r["kind"])):
            table[key]["grasps"] += 1
            table[key]["disagree"] += int(differ)
        if differ:
            pair = f"{r['floating']['reason']} -> {r['arm']['category']}"
            pairs[pair] += 1
            if len(examples[pair]) < EXAMPLES_PER_KIND:
                examples[pair].append({k: r[k] for k in ("scene", "grasp", "object_id", "kind")})

    def ranked(table: dict[str, Counter[str]]) -> list[dict[str, Any]]:
        keys = sorted(table, key=lambda key: (-table[key]["disagree"], key))
        return [{"name": key, "grasps": table[key]["grasps"], "disagree": table[key]["disagree"]} for key in keys]

    return {
        "by_family": ranked(by_family),
        "by_kind": ranked(by_kind),
        "by_categories": [{"floating -> arm": p, "count": n, "examples": examples[p]} for p, n in pairs.most_common()],
    }


def summarise(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Agreement on the labels' positives, negatives and overall (Wilson 95 % intervals), the confusion table
    and the disagreements; rows not compared (an arm error, a layout not reproduced) are counted apart."""
    compared = [r for r in rows if _counts(r)]
    pos = [r for r in compared if r["floating"]["success"]]
    neg = [r for r in compared if not r["floating"]["success"]]
    pos_agree = sum(bool(r["arm"]["success"]) for r in pos)
    neg_agree = sum(not r["arm"]["success"] for r in neg)
    categories = Counter(f"{r['floating']['category']} -> {r['arm']['category']}" for r in compared)
    skipped = [r for r in rows if not _counts(r)]
    return {
        "positives": _rate(pos_agree, len(pos)),
        "negatives": _rate(neg_agree, len(neg)),
        "overall": _rate(pos_agree + neg_agree, len(compared)),
        "confusion": {
            "floating_success": {"arm_success": pos_agree, "arm_failure": len(pos) - pos_agree},
            "floating_failure": {"arm_success": len(neg) - neg_agree, "arm_failure": neg_agree},
        },
        "categories": dict(categories.most_common()),
        "disagreements": _disagreements(compared),
        "not_compared": {
            "arm_error": sum(r["arm"]["category"] == "error" for r in rows),
            "layout_not_reproduced": sum(
                r["arm"]["category"] != "error" and r.get("layout_error_m", np.inf) > LAYOUT_TOLERANCE_M for r in rows
            ),
            "examples": [
                {k: r.get(k) for k in ("scene", "grasp", "layout_error_m")} | {"arm": r["arm"]} for r in skipped[:5]
            ],
        },
    }


def label_agreement(
    root: str | Path,
    grasps: int = 500,
    workers: int = 2,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Re-execute up to `grasps` labelled grasps of the dataset at `root` on the full arm (`workers` processes,
    each with its Rig) and compare each verdict with its floating-gripper label; progress(done, total) after
    every scene.  Returns the summary (summarise) with the settings and every grasp's row."""
    t0 = time.perf_counter()
    dataset = Dataset.open(root)
    config = AttemptConfig.from_dict(dataset.manifest["config"])
    dataset_seed = int(dataset.manifest["settings"]["seed"])
    chosen = choose_grasps(dataset, grasps, seed)
    by_scene: dict[int, list[int]] = defaultdict(list)
    for scene, k in chosen:
        by_scene[scene].append(k)
    tasks: list[Task] = [(scene, dataset.labels(scene), ks) for scene, ks in sorted(by_scene.items())]
    rows: list[dict[str, Any]] = []
    for scene_rows in _results(config, dataset_seed, tasks, workers):
        rows.extend(scene_rows)
        if progress is not None:
            progress(len(rows), len(chosen))
    rows.sort(key=lambda r: (r["scene"], r["grasp"]))
    return {
        "data": str(root),
        "settings": {"grasps": grasps, "seed": seed, "workers": workers, "dataset_seed": dataset_seed},
        "chosen": {"grasps": len(chosen), "positives": sum(r["floating"]["success"] for r in rows)},
        **summarise(rows),
        "seconds": round(time.perf_counter() - t0, 2),
        "rows": rows,
    }


def _pct(rate: dict[str, Any]) -> str:
    if rate["rate"] is None:
        return f"{'-':>8}  (0 grasps)"
    low, high = rate["ci95"]
    return f"{100 * rate['rate']:6.1f} %  [{100 * low:4.1f}, {100 * high:5.1f}]  ({rate['agree']} / {rate['grasps']})"


def format_agreement(result: dict[str, Any]) -> str:
    c = result["confusion"]
    lines = [
        f"floating label vs full arm, {result['overall']['grasps']} grasps compared ({result['seconds']:.0f} s)",
        f"  agreement on positives  {_pct(result['positives'])}",
        f"  agreement on negatives  {_pct(result['negatives'])}",
        f"  agreement overall       {_pct(result['overall'])}",
        f"{'':>18}{'arm success':>13}{'arm failure':>13}",
        f"{'floating success':<18}{c['floating_success']['arm_success']:>13}{c['floating_success']['arm_failure']:>13}",
        f"{'floating failure':<18}{c['floating_failure']['arm_success']:>13}{c['floating_failure']['arm_failure']:>13}",
    ]
    for entry in result["disagreements"]["by_categories"][:6]:
        where = ", ".join(f"scene {e['scene']} grasp {e['grasp']}" for e in entry["examples"][:3])
        lines.append(f"  {entry['count']:>4} x {entry['floating -> arm']}  (e.g. {where})")
    families = [f for f in result["disagreements"]["by_family"] if f["disagree"]][:6]
    if families:
        lines.append("  by family: " + ", ".join(f"{f['name']} {f['disagree']}/{f['grasps']}" for f in families))
    skipped = result["not_compared"]
    if skipped["arm_error"] or skipped["layout_not_reproduced"]:
        lines.append(
            f"  not compared: {skipped['arm_error']} arm errors, {skipped['layout_not_reproduced']} scenes not "
            f"reproduced (an object over {1000 * LAYOUT_TOLERANCE_M:g} mm from its label)"
        )
    return "\n".join(lines)


__all__ = [
    "ArmJudge",
    "choose_grasps",
    "format_agreement",
    "label_agreement",
    "label_pose",
    "summarise",
]
