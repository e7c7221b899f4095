"""policy.npz: the torch-free actor matches torch, loads without torch, and fails clearly."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import mavtrack
from mavtrack.cli import main
from mavtrack.cli.tasks_cmd import _toml
from mavtrack.learn.checkpoint import CheckpointError, atomic_save, load_file
from mavtrack.learn.export import export_npz, policy_from_file
from mavtrack.learn.train import TrainConfig, Trainer
from mavtrack.npz_policy import (
    NPZ_FORMAT,
    NPZ_VERSION,
    NumpyActorPolicy,
    PolicyFileError,
    load_npz_policy,
    save_npz_policy,
)
from mavtrack.policy import (
    POLICIES_ENV,
    HoldPolicy,
    RandomPolicy,
    default_policy,
    load_policy,
    policies_dir,
    policy_scales,
)
from mavtrack.pursuit import PursuitPolicy
from mavtrack.vector_env import TrackingVectorEnv
from sim.dynamics import Limits
from sim.tasks import get_task
from sim.tracking import ObservationScales, observation

SMALL = dict(hidden=(32, 24), batch_size=32, learning_starts=20, buffer_size=2000)


def _train(out: Path, algo: str = "td3", tasks=("train-1",), **kw) -> Trainer:
    t = Trainer(
        TrainConfig(
            algo=algo,
            tasks=tasks,
            episodes=1,
            seed=5,
            out=str(out),
            max_steps=40,
            agent=dict(SMALL),
            **kw,
        )
    )
    t.run()
    return t


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Trainer]:
    root = tmp_path_factory.mktemp("runs")
    return {
        "td3": _train(root / "td3"),
        "meta": _train(root / "meta", "meta-td3", ("train-1", "train-4")),
        "stacked": _train(root / "stacked", num_seeds=3),
    }


def _obs(n: int = 2000, seed: int = 0) -> np.ndarray:
    # mostly inside [-1, 1] (the env clips there), some beyond to exercise every ReLU
    return np.random.default_rng(seed).uniform(-1.5, 1.5, size=(n, 6)).astype(np.float32)


def _torch_act(actor: torch.nn.Module, obs: np.ndarray, members: int) -> np.ndarray:
    """The trainer's own ensemble forward pass on ``obs``: ``[members, N, 2]``."""
    x = torch.from_numpy(obs)[None].expand(members, -1, -1).contiguous()
    with torch.no_grad():
        return actor(x).numpy()


def test_numpy_actor_matches_torch_actor(runs: dict[str, Trainer], tmp_path: Path) -> None:
    obs = _obs()
    cases = [
        ("td3", runs["td3"].agent.actor, 1, [0]),
        ("meta", runs["meta"].agent.meta_actor, 1, [0]),
        ("stacked", runs["stacked"].agent.actor, 3, [0, 1, 2]),
    ]
    outs = {}
    for name, actor, members, ks in cases:
        ref = _torch_act(actor, obs, members)
        ckpt = runs[name].ckpt_path
        for k in ks:
            pol = load_npz_policy(export_npz(ckpt, tmp_path / f"{name}-{k}.npz", member=k))
            a = pol.act(obs)
            assert a.shape == (len(obs), 2) and a.dtype == np.float32
            assert np.abs(a - ref[k]).max() < 1e-5, (name, k)
            # and the torch policy eval loads from the same file agrees too
            t = policy_from_file(ckpt, member=k).act(obs)
            assert np.abs(a - t).max() < 1e-5
            outs[name, k] = a
        # the actions are not trivial (a zero or saturated actor would match anything)
        assert 0.01 < np.abs(outs[name, ks[0]]).mean() < 0.99
    # each stacked member is its own agent
    assert np.abs(outs["stacked", 0] - outs["stacked", 1]).max() > 1e-3
    assert np.abs(outs["stacked", 1] - outs["stacked", 2]).max() > 1e-3
    # the policy.npz `mavtrack train` writes is member 0 of its checkpoint
    for name in runs:
        written = load_npz_policy(runs[name].out / "policy.npz").act(obs)
        np.testing.assert_array_equal(written, outs[name, 0])


def test_metadata(runs: dict[str, Trainer], tmp_path: Path) -> None:
    meta = load_npz_policy(runs["meta"].out / "policy.npz").meta
    assert meta["format"] == NPZ_FORMAT and meta["version"] == NPZ_VERSION
    assert meta["algo"] == "meta-td3" and meta["tasks"] == ["train-1", "train-4"]
    assert meta["hidden"] == [32, 24] and meta["episodes"] == 1 and meta["seed"] == 5
    assert meta["limits"] == {f.name: getattr(Limits(), f.name) for f in dataclasses.fields(Limits)}
    assert meta["observation_scales"] == {"position_m": 2500.0, "d_max_m": 6000.0}
    git = subprocess.run(
        ["git", "-C", str(Path(mavtrack.__file__).parent.parent), "rev-parse", "HEAD"],
        capture_output=True,
        text=True,
    )
    if git.returncode == 0:  # a git checkout: the commit trained at, maybe "-dirty"
        assert meta["commit"].removesuffix("-dirty") == git.stdout.strip()
    st = load_npz_policy(export_npz(runs["stacked"].ckpt_path, tmp_path / "s.npz", member=2))
    assert (st.meta["member"], st.meta["members"]) == (2, 3)
    assert st.name == "td3:s.npz"
    # exporting from policy.pt and from a policy.npz keeps the provenance
    for src in (runs["td3"].out / "policy.pt", runs["td3"].out / "policy.npz"):
        again = load_npz_policy(export_npz(src, tmp_path / f"{src.suffix[1:]}.npz")).meta
        ref = load_npz_policy(runs["td3"].out / "policy.npz").meta
        assert again == ref


def test_scales_come_from_the_training_task(tmp_path: Path) -> None:
    slow = dataclasses.replace(
        get_task("train-1"),
        name="slow",
        uav_limits=Limits(speed_max=12.0, accel_max=1.5, turn_rate_max=2.0),
    )
    (tmp_path / "slow.toml").write_text(_toml(slow.to_toml_dict()))
    t = _train(tmp_path / "r", tasks=(str(tmp_path / "slow.toml"),))
    pol = load_policy(str(t.out / "policy.npz"))
    assert policy_scales(pol) == ObservationScales(limits=slow.uav_limits)
    omega, n = pol.scale_action(np.array([[1.0, -1.0]]))
    assert (omega[0], n[0]) == (2.0, -1.5)
    # ... which are the scales the env normalised this task's observations with
    env = TrackingVectorEnv(tasks=[str(tmp_path / "slow.toml")])
    obs, _ = env.reset(seed=[0])
    np.testing.assert_array_equal(obs, observation(env.world.uav, env.world.target, pol.scales))
    assert obs[0, 3] != observation(env.world.uav, env.world.target)[0, 3]  # speed term
    # a checkpoint from before provenance: the scales come from resolving its tasks
    obj = load_file(t.ckpt_path)
    del obj["provenance"]
    atomic_save(obj, tmp_path / "old.pt")
    old = load_npz_policy(export_npz(tmp_path / "old.pt", tmp_path / "old.npz"))
    assert old.scales == pol.scales and old.meta["commit"] is None
    (tmp_path / "slow.toml").unlink()
    with pytest.raises(CheckpointError, match="records no observation scales"):
        export_npz(tmp_path / "old.pt", tmp_path / "old2.npz")


def test_policy_scales_of_builtins() -> None:
    assert policy_scales(RandomPolicy(0)) == ObservationScales()
    assert policy_scales(HoldPolicy()) == ObservationScales()
    assert policy_scales(PursuitPolicy()) == ObservationScales()
    custom = ObservationScales(position_m=1000.0, limits=Limits(speed_max=10.0))
    assert policy_scales(PursuitPolicy(scales=custom)) == custom


_NO_TORCH = """
import sys
from mavtrack.npz_policy import load_npz_policy
from mavtrack.policy import load_policy, policy_scales
import numpy as np
p = load_policy(sys.argv[1])
q = load_npz_policy(sys.argv[1])
a = p.act(np.zeros((3, 6), np.float32))
from mavtrack.cli import main
rc = main(["eval", "--policy", sys.argv[1], "--episodes", "1", "--steps", "20", "--json"])
print("TORCH" if "torch" in sys.modules else "NO-TORCH", a.shape, rc, policy_scales(p).limits.dt)
"""


def test_loading_npz_leaves_torch_out(runs: dict[str, Trainer]) -> None:
    path = runs["td3"].out / "policy.npz"
    env = {**os.environ, "PYTHONPATH": str(Path(mavtrack.__file__).parent.parent)}
    out = subprocess.run(
        [sys.executable, "-c", _NO_TORCH, str(path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "NO-TORCH (3, 2) 0 1.0"


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _with(arrays: dict[str, np.ndarray], **meta_edit) -> dict[str, np.ndarray]:
    meta = json.loads(str(arrays["meta"]))
    for k, v in meta_edit.items():
        if v is ...:
            del meta[k]
        else:
            meta[k] = v
    return {**arrays, "meta": np.array(json.dumps(meta))}


def test_bad_npz_files_give_clear_errors(runs: dict[str, Trainer], tmp_path: Path) -> None:
    good = runs["td3"].out / "policy.npz"
    arr = _arrays(good)
    w0 = arr["layers.0.weight"]
    nan = w0.copy()
    nan[3, 1] = np.nan
    limits = json.loads(str(arr["meta"]))["limits"]
    no_meta = {k: v for k, v in arr.items() if k != "meta"}
    no_layer = {k: v for k, v in arr.items() if k != "layers.2.bias"}
    cases: list[tuple[str, object, str]] = [
        ("version", _with(arr, version=2), r"meta\.version 2 is not supported"),
        ("format", _with(arr, format="other"), r"meta\.format is 'other'"),
        ("missing", _with(arr, commit=...), r"meta lacks commit"),
        ("hidden", _with(arr, hidden=[32, 32]), r"layers\.1\.weight has shape \(32, 24\)"),
        ("hidden-type", _with(arr, hidden="32"), r"meta\.hidden must be a list"),
        ("limits", _with(arr, limits={"dt": 1.0}), r"meta\.limits must hold exactly"),
        ("speed", _with(arr, limits={**limits, "speed_max": -1.0}), r"meta\.limits: need 0 <="),
        ("nonfinite", _with(arr, limits={**limits, "dt": "1"}), r"meta\.limits\.dt is not a"),
        ("obsdim", _with(arr, obs_dim=7), r"meta\.obs_dim/act_dim are 7/2"),
        ("nan", {**arr, "layers.0.weight": nan}, r"layers\.0\.weight holds NaN"),
        ("shape", {**arr, "layers.0.weight": w0[:5]}, r"layers\.0\.weight has shape \(5, 32\)"),
        ("int", {**arr, "layers.0.bias": arr["layers.0.bias"].astype(int)}, r"dtype int64"),
        ("extra", {**arr, "layers.3.weight": w0}, r"unexpected array\(s\) layers\.3\.weight"),
        ("nolayer", no_layer, r"missing weight array\(s\) layers\.2\.bias"),
        ("nometa", no_meta, r"no 'meta' entry"),
        ("json", {**arr, "meta": np.array("{not json")}, r"meta is not valid JSON"),
        ("metatype", {**arr, "meta": np.arange(3)}, r"'meta' entry is not a JSON string"),
    ]
    for name, arrays, message in cases:
        path = tmp_path / f"{name}.npz"
        np.savez(path, **arrays)
        with pytest.raises(PolicyFileError, match=message) as info:
            load_npz_policy(path)
        assert str(path) in str(info.value)
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "text.npz").write_text("not a zip")
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    for name, message in (
        ("empty", "empty file"),
        ("text", r"not a \.npz \(zip\) archive"),
        ("cut", r"not a \.npz|corrupt or truncated"),
        ("absent", "no such file"),
    ):
        with pytest.raises(ValueError, match=message):
            load_npz_policy(tmp_path / f"{name}.npz")
    # a zip that is not an npz
    with zipfile.ZipFile(tmp_path / "zip.npz", "w") as z:
        z.writestr("hello.txt", "hi")
    with pytest.raises(PolicyFileError, match=r"zip\.npz: no 'meta' entry"):
        load_npz_policy(tmp_path / "zip.npz")
    # a bit flipped inside the compressed weights is caught by the zip CRC
    raw = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as z:
        info = z.getinfo("layers.1.weight.npy")
    raw[info.header_offset + 30 + len(info.filename) + 200] ^= 0xFF
    (tmp_path / "flip.npz").write_bytes(bytes(raw))
    with pytest.raises(PolicyFileError, match="corrupt or truncated"):
        load_npz_policy(tmp_path / "flip.npz")


def test_empty_files_give_clear_cli_errors(
    runs: dict[str, Trainer], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name in ("empty.pt", "empty.npz"):
        (tmp_path / name).write_bytes(b"")
        assert main(["eval", "--policy", str(tmp_path / name), "--episodes", "1"]) == 2
        err = capsys.readouterr().err
        assert f"mavtrack eval: error: {tmp_path / name}: empty file" in err
        assert "Traceback" not in err and "IndexError" not in err
    with pytest.raises(CheckpointError, match="empty file"):
        policy_from_file(tmp_path / "empty.pt")
    assert main(["export", str(tmp_path / "empty.pt"), str(tmp_path / "x.npz")]) == 2
    assert "empty file" in capsys.readouterr().err


def test_export_cli_round_trip(
    runs: dict[str, Trainer], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(runs["stacked"].ckpt_path)
    out = tmp_path / "m1.npz"
    argv = ["export", ckpt, str(out), "--member", "1", "--eval-task", "task1"]
    assert main([*argv, "--eval-episodes", "2", "--json"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["path"] == str(out) and meta["member"] == 1 and meta["members"] == 3
    pol = load_policy(str(out))
    assert pol.meta["metrics"]["task1"]["episodes"] == 2
    # the stored metrics are what `mavtrack eval` prints for the file
    assert main(["eval", "--policy", str(out), "--episodes", "2", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert {k: ev[k] for k in pol.meta["metrics"]["task1"]} == pol.meta["metrics"]["task1"]
    obs = _obs(200)
    np.testing.assert_allclose(pol.act(obs), policy_from_file(ckpt, 1).act(obs), atol=1e-5)
    # CHECKPOINT#K is the same member; the plain form is member 0
    assert main(["export", f"{ckpt}#1", str(tmp_path / "h1.npz")]) == 0
    assert "td3 member 1" in capsys.readouterr().out
    np.testing.assert_array_equal(load_policy(str(tmp_path / "h1.npz")).act(obs), pol.act(obs))
    assert main(["export", ckpt, str(tmp_path / "m0.npz")]) == 0
    assert load_policy(str(tmp_path / "m0.npz")).meta["member"] == 0
    capsys.readouterr()
    for bad, message in (
        ([ckpt, str(out)], r"exists \(use --force"),
        ([ckpt, str(tmp_path / "x.pt")], "must end in .npz"),
        ([ckpt, str(tmp_path / "x.npz"), "--member", "3"], r"member 3 out of range.*0\.\.2"),
        ([f"{ckpt}#1", str(tmp_path / "x.npz"), "--member", "2"], "different members"),
        ([str(runs["meta"].ckpt_path), str(tmp_path / "x.npz"), "--member", "1"], "one actor"),
        ([ckpt, str(tmp_path / "x.npz"), "--eval-task", "nope"], "nope"),
    ):
        assert main(["export", *bad]) == 2
        assert re.search(message, capsys.readouterr().err), message
        assert not (tmp_path / "x.npz").exists()
    assert main([*argv, "--force"]) == 0


def test_eval_npz_gives_the_metrics_of_pt(
    runs: dict[str, Trainer], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results = {}
    for spec in ("policy.npz", "policy.pt", "checkpoint.pt"):
        path = runs["meta"].out / spec
        argv = ["eval", "--policy", str(path), "--task", "task1", "--task", "task2"]
        assert main([*argv, "--episodes", "3", "--json"]) == 0
        results[spec] = json.loads(capsys.readouterr().out)["results"]
    for a, b in zip(results["policy.npz"], results["policy.pt"], strict=True):
        for k, v in a.items():
            if k == "policy":
                continue
            # Float32 products in another order differ by ~1e-7 per action; in closed loop
            # a hovering UAV (speed 0) lets its heading drift by such steps, so returns
            # agree to ~1e-4 relative, not bit for bit (docs/policies.md).
            if isinstance(v, float):
                assert v == pytest.approx(b[k], rel=1e-3, abs=1e-6), k
            else:
                assert v == b[k], k
    # member K of a stacked run evaluates with FILE#K, as the .npz of that member
    for k in range(3):
        argv = ["--task", "task1", "--episodes", "2", "--json"]
        path = runs["stacked"].ckpt_path
        assert main(["eval", "--policy", f"{path}#{k}", *argv]) == 0
        pt = json.loads(capsys.readouterr().out)
        assert pt["policy"] == f"td3:checkpoint.pt#{k}"
        npz = export_npz(path, tmp_path / f"{k}.npz", member=k)
        assert main(["eval", "--policy", str(npz), *argv]) == 0
        assert json.loads(capsys.readouterr().out)["mean_return"] == pytest.approx(
            pt["mean_return"], rel=1e-3
        )
    assert main(["eval", "--policy", f"{path}#3", "--episodes", "1"]) == 2
    assert "member 3 out of range" in capsys.readouterr().err
    assert main(["eval", "--policy", f"{npz}#1", "--episodes", "1"]) == 2
    assert "holds one actor (member 2)" in capsys.readouterr().err


def test_shipped_policy_names(
    runs: dict[str, Trainer],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.delenv(POLICIES_ENV, raising=False)
    assert policies_dir() == Path(mavtrack.__file__).resolve().parent.parent / "policies"
    folder = tmp_path / "policies"
    monkeypatch.setenv(POLICIES_ENV, str(folder))
    with pytest.raises(ValueError, match=r"unknown policy 'meta'.*none found in .*policies"):
        load_policy("meta")
    folder.mkdir()
    (folder / "meta-td3.npz").write_bytes((runs["meta"].out / "policy.npz").read_bytes())
    (folder / "td3-task1.npz").write_bytes((runs["td3"].out / "policy.npz").read_bytes())
    for name in ("meta", "meta-td3"):
        pol = load_policy(name)
        assert isinstance(pol, NumpyActorPolicy) and pol.meta["algo"] == "meta-td3"
    assert load_policy("td3").meta["algo"] == "td3"
    with pytest.raises(ValueError, match=r"unknown policy 'nope'.*meta-td3, td3-task1 in"):
        load_policy("nope")
    (folder / "meta-other.npz").write_bytes((runs["td3"].out / "policy.npz").read_bytes())
    with pytest.raises(ValueError, match="ambiguous: meta-other, meta-td3"):
        load_policy("meta")
    assert main(["eval", "--policy", "meta-td3", "--episodes", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["policy"] == "meta-td3:meta-td3.npz"
    assert main(["eval", "--policy", "nope", "--episodes", "1"]) == 2
    assert "not a shipped policy (meta-other, meta-td3, td3-task1 in" in capsys.readouterr().err


def test_auto_picks_per_task_from_defaults_toml(
    runs: dict[str, Trainer],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.delenv(POLICIES_ENV, raising=False)
    # The shipped table: the learned residual only where it beats pursuit.
    assert default_policy("evasive") == "residual-pursuit"
    assert default_policy("task2") == "residual-es"
    assert default_policy("task1") == default_policy(None) == "pursuit"
    folder = tmp_path / "policies"
    monkeypatch.setenv(POLICIES_ENV, str(folder))
    assert default_policy("task2") == "pursuit"  # no folder, no file: pursuit
    folder.mkdir()
    (folder / "td3-task1.npz").write_bytes((runs["td3"].out / "policy.npz").read_bytes())
    (folder / "defaults.toml").write_text('default = "hold"\n[tasks]\ntask2 = "td3-task1"\n')
    assert default_policy("task2") == "td3-task1" and default_policy("cv") == "hold"
    assert load_policy("auto").name == "hold"
    argv = ["eval", "--task", "task2", "--task", "cv", "--episodes", "1", "--json"]
    assert main(argv) == 0
    got = {r["task"]: r["policy"] for r in json.loads(capsys.readouterr().out)["results"]}
    assert got == {"task2": "td3:td3-task1.npz", "cv": "hold"}
    (folder / "defaults.toml").write_text("default = [1]\n")
    with pytest.raises(ValueError, match=r"defaults\.toml: want default = NAME"):
        default_policy("task1")
    (folder / "defaults.toml").write_text("default = \n")
    assert main(["eval", "--episodes", "1"]) == 2
    assert "cannot read the default policies" in capsys.readouterr().err


def test_fine_tune_from_npz(runs: dict[str, Trainer], tmp_path: Path) -> None:
    src = runs["meta"].out / "policy.npz"
    t = Trainer(
        TrainConfig(
            algo="td3",
            tasks=("task1",),
            episodes=0,
            out=str(tmp_path / "ft"),
            agent=dict(SMALL),
            init=str(src),
        )
    )
    obs = _obs(300)
    got = _torch_act(t.agent.actor, obs, 1)[0]
    np.testing.assert_allclose(got, load_npz_policy(src).act(obs), atol=1e-5)


def test_save_validates_before_writing(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    layers = [
        (rng.normal(size=(6, 8)), rng.normal(size=8)),
        (rng.normal(size=(8, 2)), rng.normal(size=2)),
    ]
    scales = ObservationScales(limits=Limits(speed_max=15.0))
    info = {"algo": "td3", "tasks": ["task1"], "episodes": 3, "seed": 1, "member": 0}
    path = save_npz_policy(tmp_path / "p.npz", layers, scales, {**info, "commit": None})
    pol = load_npz_policy(path)
    assert pol.scales == scales and pol.meta["hidden"] == [8]
    x = _obs(50)
    ref = np.tanh(np.maximum(x @ layers[0][0] + layers[0][1], 0) @ layers[1][0] + layers[1][1])
    np.testing.assert_allclose(pol.act(x), ref, atol=1e-5)
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        pol.act(np.zeros((2, 5)))
    layers[1][0][0, 0] = np.inf
    with pytest.raises(PolicyFileError, match="holds NaN or infinite"):
        save_npz_policy(tmp_path / "p.npz", layers, scales, info)
    assert load_npz_policy(path).meta["hidden"] == [8]  # the old file is intact
    assert sorted(os.listdir(tmp_path)) == ["p.npz"]


def test_the_shipped_meta_policy_reproduces_its_stored_evaluation(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """policies/meta-td3.npz (docs/results.md) loads by its short name, carries its
    provenance, and scores what its metadata says on the held-out seeds it names."""
    from mavtrack.evaluate import evaluate

    monkeypatch.delenv(POLICIES_ENV, raising=False)
    pol = load_policy("meta")
    assert isinstance(pol, NumpyActorPolicy)
    meta = pol.meta
    assert meta["algo"] == "meta-td3" and meta["tasks"] == [f"train-{i}" for i in range(1, 6)]
    assert meta["episodes"] == 30 and re.fullmatch(r"[0-9a-f]{40}", meta["commit"])
    stored = meta["metrics"]["task1"]
    assert stored["seed"] >= 1_000_000_000  # evaluation seeds, never training ones
    res = evaluate(pol, "task1", episodes=stored["episodes"], seed=stored["seed"])
    # 400 closed-loop steps amplify BLAS rounding: the same file scored 740.64 (AVX-512
    # OpenBLAS kernels, 1 or 2 threads), 741.57 (OPENBLAS_CORETYPE=Haswell, as an AVX2-only
    # AMD machine runs it), 741.97 (Haswell, 1 thread) and 741.95 (Sandybridge): a spread of
    # 1.33. The tolerance is three times that; a wrong policy or env misses it by far.
    assert res.summary["mean_return"] == pytest.approx(stored["mean_return"], abs=4.0)
