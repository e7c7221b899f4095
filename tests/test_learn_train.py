"""The training loop: metrics.csv, checkpoints, resume after interruption, bad files, CLI."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from mavtrack.cli import main
from mavtrack.learn.checkpoint import CheckpointError
from mavtrack.learn.export import policy_from_file
from mavtrack.learn.train import METRIC_COLUMNS, TrainConfig, Trainer
from mavtrack.policy import load_policy

SMALL = dict(hidden=(32, 32), batch_size=32, learning_starts=20, buffer_size=2000)


def _config(out: Path, algo: str = "td3", episodes: int = 4, **kw) -> TrainConfig:
    tasks = ("train-1", "train-2") if algo == "meta-td3" else ("train-1",)
    agent = dict(SMALL, **kw.pop("agent", {}))
    return TrainConfig(
        algo=algo,
        tasks=tasks,
        episodes=episodes,
        seed=3,
        out=str(out),
        max_steps=25,
        checkpoint_every=2,
        agent=agent,
        **kw,
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with (path / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


class Interrupt(Exception):
    pass


@pytest.mark.parametrize("algo", ["td3", "meta-td3", "ddpg"])
def test_resume_after_interrupt_matches_uninterrupted_run(tmp_path: Path, algo: str) -> None:
    full = Trainer(_config(tmp_path / "full", algo, episodes=5))
    full.run()

    def stop_after_3(trainer: Trainer, rows: list) -> None:
        if trainer.episodes_done == 3:
            raise Interrupt  # killed after episode 3's row, one past the last checkpoint

    with pytest.raises(Interrupt):
        Trainer(_config(tmp_path / "cut", algo, episodes=5)).run(on_episode=stop_after_3)
    assert len({r["episode"] for r in _rows(tmp_path / "cut")}) == 3
    resumed = Trainer(_config(tmp_path / "cut", algo, episodes=5), resume=True)
    assert resumed.episodes_done == 2  # the checkpoint of episode 2; episode 2 reruns
    resumed.run()
    a, b = _rows(tmp_path / "full"), _rows(tmp_path / "cut")
    episodes = [int(r["episode"]) for r in b]
    n_tasks = 2 if algo == "meta-td3" else 1
    assert episodes == [e for e in range(5) for _ in range(n_tasks)]  # contiguous, no repeats
    assert list(a[0]) == list(METRIC_COLUMNS)
    for ra, rb in zip(a, b, strict=True):  # same seeds -> same run, interrupted or not
        assert (ra["task"], ra["return"], ra["min_distance"]) == (
            rb["task"],
            rb["return"],
            rb["min_distance"],
        )
    for pa, pb in zip(
        full.agent.state_dict()["actor" if algo != "meta-td3" else "meta_actor"].values(),
        resumed.agent.state_dict()["actor" if algo != "meta-td3" else "meta_actor"].values(),
        strict=True,
    ):
        assert torch.equal(pa, pb)


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    t = Trainer(_config(tmp_path / "r", "meta-td3", episodes=2))
    t.run()
    u = Trainer(_config(tmp_path / "r", "meta-td3", episodes=2), resume=True)
    sa, sb = t.agent.state_dict(), u.agent.state_dict()
    for key in ("meta_actor", "meta_critic"):
        for x, y in zip(sa[key].values(), sb[key].values(), strict=True):
            assert torch.equal(x, y)
    assert torch.equal(t.agent.inner.generator.get_state(), u.agent.inner.generator.get_state())
    assert len(u.buffer) == len(t.buffer) == 50
    for k in t.buffer.storage:
        assert torch.equal(t.buffer.storage[k], u.buffer.storage[k])
    assert u.env_steps == t.env_steps and u.agent.t == t.agent.t


def test_truncation_is_stored_as_not_terminated(tmp_path: Path) -> None:
    t = Trainer(_config(tmp_path / "t", episodes=1, agent=dict(learning_starts=1000)))
    t.run()
    buf = t.buffer.storage
    assert float(buf["terminated"][0, :25].abs().sum()) == 0.0  # truncated at step 25
    # the last stored next_obs is the real final observation, not a reset one
    obs_final = t.env.world.observe()[0]
    np.testing.assert_allclose(buf["next_obs"][0, 24].numpy(), obs_final)


def test_bad_files_give_clear_errors(tmp_path: Path) -> None:
    Trainer(_config(tmp_path / "ok", episodes=1)).run()
    ckpt = tmp_path / "ok" / "checkpoint.pt"
    bad = tmp_path / "bad.pt"
    bad.write_bytes(ckpt.read_bytes()[:5000])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        policy_from_file(bad)
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="corrupt or truncated"):
        load_policy(str(tmp_path / "junk.pt"))
    torch.save({"format": "something-else"}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a mavtrack"):
        policy_from_file(tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="already holds a run"):
        Trainer(_config(tmp_path / "ok", episodes=2))
    with pytest.raises(CheckpointError, match="seed"):
        Trainer(TrainConfig(**{**_config(tmp_path / "ok").__dict__, "seed": 9}), resume=True)
    with pytest.raises(CheckpointError, match=r"agent options differ.*batch_size"):
        Trainer(_config(tmp_path / "ok", agent=dict(batch_size=64)), resume=True)
    with pytest.raises(CheckpointError, match="hidden sizes"):
        Trainer(_config(tmp_path / "ft", agent=dict(hidden=(16,)), init=str(ckpt)))
    # a damaged checkpoint in the run folder refuses to resume and is left as it was
    (tmp_path / "ok" / "checkpoint.pt").write_bytes(b"\0" * 100)
    with pytest.raises(CheckpointError, match="corrupt"):
        Trainer(_config(tmp_path / "ok", episodes=2), resume=True)
    assert len(_rows(tmp_path / "ok")) == 1


def test_policy_files_evaluate(tmp_path: Path) -> None:
    Trainer(_config(tmp_path / "m", "meta-td3", episodes=1)).run()
    for name in ("checkpoint.pt", "policy.pt"):
        pol = load_policy(str(tmp_path / "m" / name))
        a = pol.act(np.zeros((4, 6), np.float32))
        assert a.shape == (4, 2) and np.all(np.abs(a) <= 1)
    c = policy_from_file(tmp_path / "m" / "checkpoint.pt").actor.state_dict()
    p = policy_from_file(tmp_path / "m" / "policy.pt").actor.state_dict()
    assert all(torch.equal(c[k], p[k]) for k in c)
    assert (tmp_path / "m" / "policy.pt").stat().st_size < 100_000


def test_cli_meta_then_fine_tune(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    small = ["--set", "hidden=32,32", "--set", "batch_size=16", "--set", "learning_starts=10"]
    common = ["--episodes", "2", "--max-steps", "20", "--no-progress", *small]
    x = tmp_path / "x"
    assert main(["train", "--algo", "meta-td3", "--out", str(x), *common]) == 0
    assert {r["task"] for r in _rows(x)} == {f"train-{i}" for i in range(1, 6)}
    y = tmp_path / "y"
    init = ["--init", str(x / "checkpoint.pt")]
    assert main(["train", "--algo", "td3", "--task", "task1", *init, "--out", str(y), *common]) == 0
    assert (
        main(["eval", "--policy", str(y / "policy.pt"), "--task", "task1", "--episodes", "1"]) == 0
    )
    assert main(["train", "--algo", "td3", "--out", str(y), *common]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_kill_and_resume_subprocess(tmp_path: Path) -> None:
    """SIGKILL a real ``mavtrack train`` mid-run; ``--resume``: no lost or repeated episodes."""
    out = tmp_path / "k"
    args = [
        sys.executable,
        "-m",
        "mavtrack",
        "train",
        "--algo",
        "td3",
        "--task",
        "train-1",
        "--out",
        str(out),
        "--episodes",
        "400",
        "--max-steps",
        "10",
        "--checkpoint-every",
        "3",
        "--no-progress",
        "--set",
        "hidden=16",
        "--set",
        "learning_starts=5",
        "--set",
        "batch_size=8",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # The kill follows the run's own progress: once metrics.csv holds 8 rows and its last
    # row is past the last checkpoint (every 3 episodes), however long that takes.
    while True:
        rows = len(_rows(out)) if (out / "metrics.csv").exists() else 0
        if rows >= 8 and rows % 3 != 0:
            break
        if proc.poll() is not None:
            pytest.fail(f"train exited before the kill: {proc.stderr.read().decode()}")
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = len(_rows(out))
    assert 8 <= killed_at < 400
    # --resume takes every flag not given from the checkpoint
    resume = [sys.executable, "-m", "mavtrack", "train", "--resume", "--out", str(out)]
    resume += ["--episodes", str(killed_at + 3), "--no-progress"]
    done = subprocess.run(resume, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    episodes = [int(r["episode"]) for r in _rows(out)]
    assert episodes == list(range(killed_at + 3))


def test_stacked_seeds_are_independent_members(tmp_path: Path) -> None:
    cfg = _config(tmp_path / "s", episodes=2, num_seeds=3)
    t = Trainer(cfg)
    t.run()
    rows = _rows(tmp_path / "s")
    assert [(r["episode"], r["member"]) for r in rows] == [
        (str(e), str(j)) for e in range(2) for j in range(3)
    ]
    assert len({r["return"] for r in rows}) == 6  # own init, noise and episodes each
    w = t.agent.actor.flat_params()[0]
    assert not torch.equal(w[0], w[1])
    assert policy_from_file(tmp_path / "s" / "policy.pt").actor.members == 1


def test_train_takes_evals_reward_options(tmp_path: Path) -> None:
    """``band_mode`` reaches the training env (and the checkpoint): with Eq. 8 read
    literally, the band between D and L (where train-1 starts) is penalised."""
    returns = {}
    for mode in ("band", "eq8"):
        cfg = _config(tmp_path / mode, episodes=1, band_mode=mode, agent=dict(learning_starts=99))
        t = Trainer(cfg)
        assert t.env.reward_params.band_mode == mode
        t.run()
        returns[mode] = float(_rows(tmp_path / mode)[0]["return"])
    # same seed, same random warm-up actions, same trajectory: only r_e differs
    assert returns["eq8"] < returns["band"] - 10, returns
    with pytest.raises(CheckpointError, match="band_mode"):
        Trainer(_config(tmp_path / "eq8", episodes=2, band_mode="band"), resume=True)
    with pytest.raises(ValueError, match="band_mode"):
        _config(tmp_path / "x", band_mode="nope")


def test_cli_flags_are_generated_from_the_configs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import dataclasses

    from mavtrack.cli import build_parser
    from mavtrack.learn.config import MetaTD3Config, TD3Config

    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    for f in dataclasses.fields(MetaTD3Config):
        assert "--" + f.name.replace("_", "-") in help_text, f.name
    assert f"(default: {TD3Config.batch_size})" in help_text
    out = tmp_path / "g"
    argv = ["train", "--out", str(out), "--episodes", "1", "--max-steps", "20", "--no-progress"]
    argv += ["--hidden", "16,16", "--batch-size", "8", "--learning-starts", "5", "--no-bf16"]
    argv += ["--band-mode", "eq8", "--threads", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "bf16 off; 1 torch thread(s) (--threads); subnormals flushed to zero" in printed
    # ... and they are: a subnormal input reads as 0 (DAZ), a product that would be
    # subnormal comes out 0 (FTZ).
    assert (torch.tensor([1e-39]) * 1.0).item() == 0.0
    assert (torch.tensor([1e-30]) * torch.tensor([1e-10])).item() == 0.0
    saved = torch.load(out / "checkpoint.pt", weights_only=True)
    agent = saved["agent_config"]
    assert (agent["hidden"], agent["batch_size"], agent["learning_starts"]) == ((16, 16), 8, 5)
    assert agent["bf16"] is False and saved["train_config"]["band_mode"] == "eq8"
    assert main(["train", "--beta", "0.5", "--out", str(tmp_path / "b")]) == 2
    assert "--beta applies to --algo meta-td3 only" in capsys.readouterr().err
