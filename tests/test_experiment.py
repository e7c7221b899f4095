"""``mavtrack experiment`` at a tiny scale, through Ray and through the sequential fallback."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

from mavtrack.cli import main
from mavtrack.experiment import SPECS_DIR
from mavtrack.experiment.runner import plan, ray_available, run_experiment
from mavtrack.experiment.spec import SpecError, load_spec, spec_from_dict
from sim.seeds import TEST_SEED_START, VALIDATION_SEED_START

TINY = SPECS_DIR / "tiny.toml"


def test_builtin_specs_load_and_keep_test_tasks_out_of_training():
    for path in SPECS_DIR.glob("*.toml"):
        spec = load_spec(path)
        assert not set(spec.meta_tasks) & set(spec.test_tasks + spec.heldout_tasks)
    with pytest.raises(SpecError, match="both meta-training and test"):
        spec_from_dict({"meta": {"tasks": ["task1"]}, "finetune": {"tasks": ["task1"]}})
    with pytest.raises(SpecError, match=r"unknown key \[meta\] 'episode'"):
        spec_from_dict({"meta": {"episode": 3}}, "x.toml")


def test_plan_orders_fine_tuning_after_its_meta_run():
    spec = load_spec(TINY)
    jobs = plan(spec)
    index = {j.key: i for i, j in enumerate(jobs)}
    for job in jobs:
        dep = job.init or job.after
        if dep:
            assert index[dep] < index[job.key]
    keys = set(index)
    assert {"meta/t0", "meta/t1", "finetune/task1/meta-td3/t1", "finetune/task1/ddpg/t0"} <= keys
    # the control arm: the same tasks, episodes and env seeds as the meta-training, and
    # fine-tuned exactly as the meta-policy is
    by = {j.key: j for j in jobs}
    for i in range(spec.trials):
        meta, mt = by[f"meta/t{i}"], by[f"mt/t{i}"]
        assert mt.algo == "mt-td3" and (mt.tasks, mt.episodes, mt.seed) == (
            meta.tasks, meta.episodes, meta.seed
        )  # fmt: skip
        ft_meta, ft_mt = by[f"finetune/task1/meta-td3/t{i}"], by[f"finetune/task1/mt-td3/t{i}"]
        assert ft_mt.init == f"mt/t{i}" and ft_meta.init == f"meta/t{i}"
        assert dataclasses.replace(ft_mt, key="", arm="", init="") == dataclasses.replace(
            ft_meta, key="", arm="", init=""
        )
    assert not any(
        j.algo == "mt-td3" for j in plan(dataclasses.replace(spec, multitask_control=False))
    )
    stacked = {j.key: j for j in plan(spec, stack_seeds=True)}
    assert stacked["finetune/task1/td3/s"].num_seeds == spec.trials


def _check(summary: dict, spec) -> None:
    rows = summary["rows"]
    arms = {(r["task"], r["arm"]) for r in rows}
    for arm in ("meta-td3", "mt-td3", "td3", "ddpg", "zero-shot", "mt-zero-shot", "pursuit"):
        assert ("task1", arm) in arms
    assert ("cv", "zero-shot") in arms and ("cv", "pursuit") in arms
    assert ("cv", "mt-zero-shot") in arms
    first = {"test": TEST_SEED_START, "validation": VALIDATION_SEED_START}[spec.eval_block]
    for r in rows:
        assert r["eval_seeds"][0] == first  # seeds no training run or choice draws
        assert len(r["eval_returns"]) == spec.eval_episodes
        if r["arm"] in ("meta-td3", "mt-td3", "td3", "ddpg"):
            assert len(r["curve"]) == spec.finetune_episodes
    per_trial = [r for r in rows if r["arm"] == "td3"]
    assert sorted(r["trial"] for r in per_trial) == list(range(spec.trials))


def test_sequential_run_resumes_and_reports(tmp_path: Path, capsys):
    spec = load_spec(TINY)
    out = tmp_path / "exp"
    summary = run_experiment(spec, out, backend="sequential")
    _check(summary, spec)
    # the protocol's size, as specs are sized from it: every training job's task-updates
    import csv

    done = sum(
        int(r["updates"]) for f in out.rglob("metrics.csv") for r in csv.DictReader(f.open())
    )
    assert done == spec.task_updates()["total"] > 0
    stamp = (out / "meta/t0/result.json").stat().st_mtime_ns
    # A job killed before its first checkpoint left only a metrics.csv: it starts over.
    killed = out / "finetune/task1/ddpg/t1"
    for name in ("result.json", "checkpoint.pt", "policy.pt", "policy.npz"):
        (killed / name).unlink(missing_ok=True)
    seen = []
    run_experiment(spec, out, backend="sequential", on_done=lambda j, s: seen.append(s))
    assert (out / "meta/t0/result.json").stat().st_mtime_ns == stamp  # skipped, not rerun
    assert main(["experiment", "report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Table 2" in text and "847.24" in text and "Table 5" in text
    assert "multi-task TD3 fine-tuned" in text and "Welch" in text
    assert "run shorter than the window (40 episodes" in text  # 2-episode runs
    assert "not reached (0/" not in text.split("paper's reading")[1].split("###")[0]
    other = dataclasses.replace(spec, trials=1)
    with pytest.raises(ValueError, match="another spec"):
        run_experiment(other, out, backend="sequential")


@pytest.mark.skipif(
    not hasattr(__import__("mavtrack.policy").policy, "split_member"),
    reason="needs FILE#K member loading (mavtrack.policy.split_member)",
)
def test_stacked_baselines_evaluate_every_member(tmp_path: Path):
    spec = load_spec(TINY)
    summary = run_experiment(spec, tmp_path / "exp", backend="sequential", stack_seeds=True)
    td3 = [r for r in summary["rows"] if r["arm"] == "td3"]
    assert sorted(r["trial"] for r in td3) == [0, 1]
    assert td3[0]["eval"]["mean_return"] != td3[1]["eval"]["mean_return"]


@pytest.mark.skipif(
    not ray_available() and not os.environ.get("CI"),
    reason="Ray not installed (extra 'ray'); CI installs it and runs this",
)
def test_ray_backend_matches_sequential(tmp_path: Path):
    spec = load_spec(TINY)
    seq = run_experiment(spec, tmp_path / "seq", backend="sequential")
    ray = run_experiment(spec, tmp_path / "ray", backend="ray")
    key = lambda r: (r["job"], r["task"], r["trial"])  # noqa: E731
    a = {key(r): r["eval"]["mean_return"] for r in seq["rows"]}
    b = {key(r): r["eval"]["mean_return"] for r in ray["rows"]}
    assert a.keys() == b.keys()
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-3), k
