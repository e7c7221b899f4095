"""Run an experiment: plan its jobs, run them as Ray tasks or one after another, resume.

Layout of an experiment folder::

    EXP/spec.json                      the spec as run
    EXP/meta/t{i}/                     Meta-TD3 on the training modes, trial i
    EXP/mt/t{i}/                       multi-task TD3 (the control) on the same, trial i
    EXP/finetune/{task}/meta-td3/t{i}  TD3 fine-tuned from meta/t{i} on a test task
    EXP/finetune/{task}/mt-td3/t{i}    TD3 fine-tuned from mt/t{i}, exactly the same way
    EXP/finetune/{task}/{td3,ddpg}/t{i}  from random init (or one stacked run, ``s/``)
    EXP/zeroshot/t{i}/                 the meta-policy of trial i, evaluated untrained
    EXP/zeroshot-mt/t{i}/              the multi-task policy of trial i, untrained
    EXP/pursuit/                       the classical baseline on the same seeds
    EXP/summary.json                   every job's result, gathered

Each job folder gets ``result.json`` (written atomically) when the job is done; running
the experiment again skips those jobs and resumes unfinished training from its
checkpoint. Evaluation uses the same seeds for every arm: ``spec.eval_seed … +
eval_episodes - 1``, the sealed test block by default (:mod:`sim.seeds`), which no
training or choice draws.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from mavtrack.experiment.spec import ExperimentSpec
from mavtrack.learn.config import TD3Config
from mavtrack.metrics import json_safe

RESULT = "result.json"
SUMMARY = "summary.json"


@dataclass(frozen=True)
class Job:
    """One unit of work: train (maybe) and evaluate, in ``root / key``."""

    key: str
    arm: str
    """``meta-td3`` / ``mt-td3`` (fine-tuned), ``td3``, ``ddpg``, ``meta-train``,
    ``mt-train``, ``zero-shot``, ``mt-zero-shot``, ``pursuit``."""
    tasks: tuple[str, ...]
    """Training tasks (or, for evaluation-only jobs, the tasks evaluated)."""
    trial: int | None = None
    algo: str | None = None
    """Training algorithm; None for evaluation-only jobs."""
    episodes: int = 0
    seed: int = 0
    num_seeds: int = 1
    init: str | None = None
    """Key of the job whose checkpoint initialises this one (it must finish first)."""
    after: str | None = None
    """Key of a job that must finish first (its policy is evaluated here)."""
    eval_tasks: tuple[str, ...] = ()
    agent: dict[str, Any] = field(default_factory=dict)


def plan(spec: ExperimentSpec, stack_seeds: bool = False) -> list[Job]:
    """Every job of ``spec``, each after the jobs it depends on."""
    jobs: list[Job] = []
    n = spec.trials
    # The control gets every inner-TD3 override of the meta-training (batch size, lr, ...),
    # not the meta-step ones (beta, reset, ...), which it has no use for.
    td3_fields = {f.name for f in fields(TD3Config)}
    mt_agent = {**spec.agent, **{k: v for k, v in spec.meta_agent.items() if k in td3_fields}}
    all_eval = spec.test_tasks + spec.heldout_tasks
    for i in range(n):
        jobs.append(
            Job(
                f"meta/t{i}", "meta-train", spec.meta_tasks, i, "meta-td3", spec.meta_episodes,
                spec.seed + i, agent={**spec.agent, **spec.meta_agent},
            )
        )  # fmt: skip
        jobs.append(
            Job(f"zeroshot/t{i}", "zero-shot", (), i, after=f"meta/t{i}", eval_tasks=all_eval)
        )
        if spec.multitask_control:
            # The control: the same tasks, episodes, env seeds and updates, no meta step.
            jobs.append(
                Job(
                    f"mt/t{i}", "mt-train", spec.meta_tasks, i, "mt-td3", spec.meta_episodes,
                    spec.seed + i, agent=dict(mt_agent),
                )
            )  # fmt: skip
            jobs.append(
                Job(f"zeroshot-mt/t{i}", "mt-zero-shot", (), i, after=f"mt/t{i}",
                    eval_tasks=all_eval)
            )  # fmt: skip
    extra = spec.heldout_tasks if spec.finetune_heldout else ()
    pretrained = [("meta-td3", "meta")] + ([("mt-td3", "mt")] if spec.multitask_control else [])
    for task in (*spec.test_tasks, *extra):
        baselines = spec.baselines if task in spec.test_tasks else ("td3",)
        for arm, src in pretrained:
            for i in range(n):
                jobs.append(
                    Job(
                        f"finetune/{task}/{arm}/t{i}", arm, (task,), i, "td3",
                        spec.finetune_episodes, spec.seed + i, init=f"{src}/t{i}",
                        eval_tasks=(task,), agent=dict(spec.agent),
                    )
                )  # fmt: skip
        for algo in baselines:
            if stack_seeds:
                jobs.append(
                    Job(
                        f"finetune/{task}/{algo}/s", algo, (task,), None, algo,
                        spec.finetune_episodes, spec.seed, num_seeds=n, eval_tasks=(task,),
                        agent=dict(spec.agent),
                    )
                )  # fmt: skip
                continue
            for i in range(n):
                jobs.append(
                    Job(
                        f"finetune/{task}/{algo}/t{i}", algo, (task,), i, algo,
                        spec.finetune_episodes, spec.seed + i, eval_tasks=(task,),
                        agent=dict(spec.agent),
                    )
                )  # fmt: skip
    jobs.append(Job("pursuit", "pursuit", (), eval_tasks=all_eval))
    return jobs


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(json_safe(obj), indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _training_curves(metrics_csv: Path, members: int) -> list[list[float]]:
    """Per member, the training return of each episode (mean over tasks for Meta-TD3)."""
    import csv

    by: dict[int, dict[int, list[float]]] = {m: {} for m in range(members)}
    with metrics_csv.open(newline="") as f:
        for row in csv.DictReader(f):
            m = int(row.get("member") or 0)
            by.setdefault(m, {}).setdefault(int(row["episode"]), []).append(float(row["return"]))
    return [[sum(v) / len(v) for _, v in sorted(eps.items())] for _, eps in sorted(by.items())]


def run_job(job: Job, root: str, spec: ExperimentSpec, _dep: Any = None) -> list[dict[str, Any]]:
    """Train and/or evaluate ``job``; returns its result rows (one per member and task).

    ``_dep`` only orders Ray tasks (the result of the job this one waits for).
    """
    import torch

    from mavtrack.evaluate import evaluate
    from mavtrack.learn.train import TrainConfig, Trainer
    from mavtrack.policy import load_policy
    from sim.tasks import resolve_task

    torch.set_num_threads(1)
    base = Path(root)
    out = base / job.key
    done = out / RESULT
    if done.exists():
        return json.loads(done.read_text(encoding="utf-8"))["rows"]
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    curves: list[list[float]] = []
    policies: list[tuple[str, str]] = []  # (policy spec, label)
    if job.algo is not None:
        cfg = TrainConfig(
            algo=job.algo,
            tasks=job.tasks,
            episodes=job.episodes,
            seed=job.seed,
            out=str(out),
            max_steps=spec.max_steps,
            init=str(base / job.init / "checkpoint.pt") if job.init else None,
            agent=dict(job.agent),
            num_seeds=job.num_seeds,
        )
        resume = (out / "checkpoint.pt").exists()
        if not resume:  # killed before its first checkpoint: nothing to keep
            (out / "metrics.csv").unlink(missing_ok=True)
        Trainer(cfg, resume=resume).run(progress=False)
        curves = _training_curves(out / "metrics.csv", job.num_seeds)
        ckpt = out / "checkpoint.pt"
        policies = [(f"{ckpt}#{m}" if job.num_seeds > 1 else str(ckpt), job.arm)
                    for m in range(job.num_seeds)]  # fmt: skip
    elif job.arm in ("zero-shot", "mt-zero-shot"):
        policies = [(str(base / (job.after or "") / "checkpoint.pt"), job.arm)]
    else:
        policies = [("pursuit", job.arm)]
    train_s = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    for m, (pspec, arm) in enumerate(policies):
        for task in job.eval_tasks:
            policy = load_policy(pspec, task=resolve_task(task))
            res = evaluate(policy, task, episodes=spec.eval_episodes, seed=spec.eval_seed)
            rows.append(
                {
                    "job": job.key,
                    "arm": arm,
                    "task": task,
                    "trial": job.trial if job.num_seeds == 1 else m,
                    "seed": job.seed + (m if job.num_seeds > 1 else 0),
                    "train_episodes": job.episodes if job.algo else 0,
                    "train_wall_s": train_s / max(len(policies), 1),
                    "curve": curves[m] if curves else [],
                    "eval": res.summary,
                    "eval_seeds": [spec.eval_seed, spec.eval_seed + spec.eval_episodes - 1],
                    "eval_block": spec.eval_block,
                    "eval_returns": [ep["return"] for ep in res.episodes],
                }
            )
    _write_json(done, {"job": job.key, "wall_s": time.perf_counter() - t0, "rows": rows})
    return rows


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_experiment(
    spec: ExperimentSpec,
    root: str | Path,
    backend: str = "auto",
    address: str | None = None,
    stack_seeds: bool = False,
    on_done: Callable[[Job, float], None] | None = None,
) -> dict[str, Any]:
    """Run every unfinished job of ``spec`` under ``root``; returns the summary.

    ``backend``: ``"ray"`` (Ray tasks, local or on the cluster at ``address``),
    ``"sequential"``, or ``"auto"`` (Ray when it is installed).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    saved = root / "spec.json"
    if saved.exists():
        old = json.loads(saved.read_text(encoding="utf-8"))
        if old.get("spec") != json_safe(spec.to_dict()) or old.get("stack_seeds") != stack_seeds:
            raise ValueError(
                f"{root} holds an experiment with another spec; choose another folder "
                "(or delete it to start over)"
            )
    else:
        _write_json(saved, {"spec": spec.to_dict(), "stack_seeds": stack_seeds})
    jobs = plan(spec, stack_seeds)
    if backend == "auto":
        backend = "ray" if ray_available() else "sequential"
    t0 = time.perf_counter()
    if backend == "ray":
        results = _run_ray(jobs, root, spec, address, on_done)
    elif backend == "sequential":
        results = {}
        for job in jobs:
            s = time.perf_counter()
            results[job.key] = run_job(job, str(root), spec)
            if on_done:
                on_done(job, time.perf_counter() - s)
    else:
        raise ValueError(f"unknown backend {backend!r}: ray, sequential or auto")
    rows = [r for job in jobs for r in results[job.key]]
    summary = {
        "spec": spec.to_dict(),
        "backend": backend,
        "stack_seeds": stack_seeds,
        "wall_s_this_run": time.perf_counter() - t0,
        "rows": rows,
    }
    _write_json(root / SUMMARY, summary)
    return summary


def _run_ray(
    jobs: list[Job],
    root: Path,
    spec: ExperimentSpec,
    address: str | None,
    on_done: Callable[[Job, float], None] | None,
) -> dict[str, list[dict[str, Any]]]:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            # Workers import this package from the driver's path.
            runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(_import_roots())}},
        )
    try:
        remote = ray.remote(num_cpus=1)(run_job)
        refs: dict[str, Any] = {}
        t0: dict[Any, float] = {}
        by_ref: dict[Any, Job] = {}
        for job in jobs:
            dep_key = job.init or job.after
            dep = refs.get(dep_key) if dep_key else None
            ref = remote.remote(replace(job), str(root), spec, dep)
            refs[job.key] = ref
            by_ref[ref] = job
            t0[ref] = time.perf_counter()
        pending = list(refs.values())
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                ray.get(ref)  # raise a job's error here
                if on_done:
                    on_done(by_ref[ref], time.perf_counter() - t0[ref])
        return {k: ray.get(r) for k, r in refs.items()}
    finally:
        if started:
            ray.shutdown()


def _import_roots() -> list[str]:
    """Folders that hold ``mavtrack`` and ``sim`` (the source tree), then PYTHONPATH."""
    import mavtrack
    import sim

    roots = {
        str(Path(mavtrack.__file__).resolve().parents[1]),
        str(Path(sim.__file__).resolve().parents[1]),
    }
    extra = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return [*sorted(roots), *extra]
