"""Recordings read back with rerun's own reader: every view shows data, metrics survive."""

import json
import math

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from mavtrack.cli import main
from mavtrack.evaluate import evaluate
from mavtrack.metrics import episode_metrics
from mavtrack.pursuit import PursuitPolicy
from mavtrack.recording import FlightRecorder
from mavtrack.recording.query import matching
from mavtrack.recording.readback import (
    episode_metrics_from_file,
    read_entities,
    read_meta,
    read_series,
    read_views,
    view_contents,
)


@pytest.fixture(autouse=True)
def strict():
    rr.set_strict_mode(True)


def rows(path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().collect().stream():
        if not chunk.is_static:
            out[chunk.entity_path] = out.get(chunk.entity_path, 0) + chunk.num_rows
    return out


def test_query_rules_follow_rerun():
    ents = ["/ep0/distance/d", "/ep0/distance/D", "/ep1/distance/d", "/ep0/reward", "/summary"]
    assert matching("/**/distance", "/", ents) == []  # `/**` is only a trailing wildcard
    assert matching("$origin/**", "/ep0/distance", ents) == ["/ep0/distance/D", "/ep0/distance/d"]
    assert matching(["+ /ep0/**", "- /ep0/distance/**", "+ /ep0/distance/d"], "/", ents) == [
        "/ep0/distance/d",
        "/ep0/reward",
    ]
    assert matching("/ep1/distance/d\n/summary", "/", ents) == ["/ep1/distance/d", "/summary"]
    assert matching("$origin/**", "/", ents) == sorted(ents)


def test_the_check_catches_an_empty_view(tmp_path):
    path = tmp_path / "old.rrd"
    bp = rrb.Blueprint(
        rrb.TimeSeriesView(name="distance", origin="/metrics", contents="/**/distance"),
        rrb.TimeSeriesView(name="text as plot", origin="/summary"),
    )
    rec = rr.RecordingStream("mavtrack-test")
    rec.save(str(path), default_blueprint=bp)
    rec.set_time("step", sequence=1)
    rec.log("/metrics/ep0/distance", rr.Scalars(5.0))
    rec.log("/summary", rr.TextDocument("hi"), static=True)
    rec.flush()
    rec.disconnect()
    shown = {v.name: e for v, e in view_contents(path).items()}
    assert shown == {"distance": [], "text as plot": []}


def test_eval_recording_every_view_shows_data(tmp_path):
    path = tmp_path / "eval.rrd"
    args = "eval --task task1 --episodes 3 --seed 0 --allow-training-seeds --steps 120 --json"
    args += " --record"
    assert main([*args.split(), str(path)]) == 0
    views = view_contents(path)
    empty = [v.name for v, e in views.items() if not e]
    assert not empty, empty
    names = [v.name for v in views]
    # the overview (2 maps, distance, summary) + 6 views per episode
    assert len(names) == 4 + 3 * 6
    for i in range(3):
        assert f"ep {i} (seed {i}): target-centred (UAV - target, north up)" in names
    overview = next(e for v, e in views.items() if v.name.startswith("all episodes: target"))
    assert {f"/ep{i}/relative/path" for i in range(3)} <= set(overview)
    assert "/ep0/relative/rings" in overview
    n = rows(path)
    assert n["/ep2/world/uav"] == 121 and n["/ep2/relative/uav"] == 121
    assert n["/ep1/distance/d"] == 120 and n["/ep1/reward"] == 120 and n["/ep1/action"] == 120
    ents = read_entities(path)
    assert {"Points2D:positions", "Arrows2D:vectors"} <= ents["/ep0/world/uav"]
    # the reward terms are named series that add up to r (Eq. 9)
    _, r = read_series(path, "/ep0/reward")
    assert r.shape == (120, 4)
    np.testing.assert_allclose(r[:, 0], r[:, 1:].sum(axis=1), atol=1e-9)
    _, r_sim = read_series(path, "/ep0/reward", timeline="sim_time")
    assert r_sim.shape == (120, 4)


def test_eval_recording_metrics_read_back(tmp_path, capsys):
    path = tmp_path / "eval.rrd"
    args = ["eval", "--task", "task2", "--policy", "pursuit", "--episodes", "2", "--seed", "3"]
    args += ["--allow-training-seeds"]
    args += ["--json"]
    assert main([*args, "--record", str(path)]) == 0
    capsys.readouterr()
    direct = evaluate(PursuitPolicy(), "task2", episodes=2, seed=3)
    meta, eps = episode_metrics_from_file(path)
    assert meta["task"] == "task2" and meta["policy"] == "pursuit" and meta["kind"] == "eval"
    for got, want in zip(eps, direct.episodes, strict=True):
        for k in ("return", "min_distance", "mean_distance", "fluctuation", "capture_step"):
            assert got[k] == pytest.approx(want[k]), k
    assert main(["replay", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["summary"]["mean_return"] == pytest.approx(direct.summary["mean_return"])
    assert [e["episode"] for e in out["episodes"]] == ["ep0", "ep1"]
    assert main(["replay", str(path), "--summary"]) == 0
    text = capsys.readouterr().out
    assert "ep1" in text and f"{direct.episodes[1]['return']:.1f}" in text


def test_replay_without_a_display_prints_the_metrics(tmp_path, capsys, monkeypatch):
    path = tmp_path / "eval.rrd"
    assert main(f"eval --episodes 2 --steps 50 --json --record {path}".split()) == 0
    capsys.readouterr()
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert main(["replay", str(path)]) == 0
    out = capsys.readouterr()
    assert "no display" in out.err and "ep0" in out.out and "ep1" in out.out


def test_eval_recording_is_linear_in_steps(tmp_path):
    sizes = []
    for steps in (100, 400):
        path = tmp_path / f"e{steps}.rrd"
        args = (
            f"eval --task task1 --episodes 2 --seed 0 --allow-training-seeds --steps {steps} "
            f"--json --record {path}"
        )
        assert main(args.split()) == 0
        sizes.append(path.stat().st_size)
    per_step = (sizes[1] - sizes[0]) / (300 * 2)
    assert per_step < 400, per_step  # bytes per episode-step: columns, no re-logging


def uav_state():
    return np.array([-800.0, -600.0, 0.6, 20.0])


def synthetic_flight(path, steps=30, **kw):
    """A flight written through the public API: 1 Hz decisions, 10 Hz telemetry."""
    fr = FlightRecorder(path, meta={"task": "task1", "policy": "pursuit", "link": "udp"}, **kw)
    uav = np.array([-800.0, -600.0, 0.6, 20.0])
    tgt = np.array([0.0, 0.0, 1.0, 8.0])
    fr.log_event(0.0, "mode", "GUIDED")
    rewards, dists = [], []
    for k in range(steps):
        t = float(k)
        for j in range(10):
            s = t + j / 10
            fr.log_telemetry(s, uav, uav[3] * math.cos(uav[2]), uav[3] * math.sin(uav[2]))
            if j % 5 == 0:
                fr.log_target_report(s, tgt[0] + 3.0, tgt[1] - 2.0)
        d = float(np.hypot(*(tgt[:2] - uav[:2])))
        terms = {"r_d": -0.7 * d / 6000, "r_psi": -0.01, "r_e": 3.0 if d < 100 else 0.0}
        r = sum(terms.values())
        fr.log_step(
            k,
            t,
            uav,
            tgt if k % 2 else tgt[:2],
            d,
            r,
            terms,
            np.array([0.1, -0.5]),
            {"heading": 0.6, "speed": 20.0, "vn": 16.5, "ve": 11.3},
            setpoint_rate_hz=10.0,
        )
        rewards.append(r)
        dists.append(d)
        uav = uav + np.array([20 * math.sin(0.6), 20 * math.cos(0.6), 0, 0])
        tgt = tgt + np.array([8 * math.sin(1.0), 8 * math.cos(1.0), 0, 0])
    fr.log_event(steps - 0.5, "failsafe", "link lost for 2 s", level="warn")
    return fr, dists, rewards


def test_flight_recorder_reads_back_with_every_view_filled(tmp_path):
    path = tmp_path / "flight.rrd"
    fr, dists, rewards = synthetic_flight(path)
    assert fr.close({"setpoints sent": 300, "link": "udp:127.0.0.1:14550"}) == path
    assert fr.close() == path  # twice is harmless
    views = view_contents(path)
    empty = [v.name for v, e in views.items() if not e]
    assert not empty, empty
    kinds = {v.kind for v in views}
    assert {"2D", "TimeSeries", "TextDocument", "TextLog"} <= kinds
    n = rows(path)
    assert n["/flight/distance/d"] == 30
    assert n["/flight/reward"] == 30 and n["/flight/action"] == 30
    assert n["/flight/vn/measured"] == 30 + 300  # decisions + telemetry
    assert n["/flight/vn/commanded"] == 30 and n["/flight/setpoint_rate/hz"] == 30
    assert n["/flight/world/target_report"] == 60
    assert n["/flight/events"] == 2
    ents = read_entities(path)
    for e in ("/flight/world/uav_path/b0", "/flight/relative/path/b0", "/flight/world/uav"):
        assert e in ents, e
    _, d = read_series(path, "/flight/distance/d")
    np.testing.assert_allclose(d[:, 0], dists)
    _, h = read_series(path, "/flight/heading/commanded")
    np.testing.assert_allclose(h[:, 0], math.degrees(0.6))
    # sim_time is a duration timeline stored in nanoseconds: read back in seconds, also
    # at times that are no whole number of microseconds.
    t_meas, _ = read_series(path, "/flight/vn/measured", timeline="sim_time")
    np.testing.assert_allclose(np.unique(t_meas), np.arange(300) / 10, atol=1e-9)
    odd = FlightRecorder(tmp_path / "odd.rrd", meta={"task": "task1"})
    for k in range(4):
        odd.log_telemetry(k / 3, uav_state(), 1.0, 2.0)
    t_odd, _ = read_series(odd.close(), "/flight/vn/measured", timeline="sim_time")
    np.testing.assert_allclose(t_odd, np.arange(4) / 3, atol=1e-9)
    meta, eps = episode_metrics_from_file(path)
    assert meta["kind"] == "flight" and meta["link"] == "udp"
    want = episode_metrics(dists, rewards)
    assert eps[0]["return"] == pytest.approx(want["return"])
    assert eps[0]["min_distance"] == pytest.approx(want["min_distance"])
    assert read_meta(path)["episodes"] == ["flight"]
    assert any(v.kind == "TextLog" for v in read_views(path))


def test_flight_paths_grow_linearly(tmp_path):
    sizes = []
    for steps in (40, 160):
        fr, _, _ = synthetic_flight(tmp_path / f"f{steps}.rrd", steps)
        sizes.append(fr.close().stat().st_size)
    per_step = (sizes[1] - sizes[0]) / 120
    assert per_step < 12_000, per_step  # 10 telemetry rows + one decision row per step


def test_flight_recorder_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="path"):
        FlightRecorder()
    with pytest.raises(ValueError, match=r"\.rrd"):
        FlightRecorder(tmp_path / "x.txt")
    fr = FlightRecorder(tmp_path / "bad.rrd")
    good = dict(
        step=0,
        sim_time_s=0.0,
        uav=np.zeros(4),
        target=np.zeros(2),
        distance=1.0,
        reward=0.0,
        reward_terms={"r_d": 0.0, "r_psi": 0.0, "r_e": 0.0},
        action=np.zeros(2),
        commanded={"heading": 0.0, "speed": 1.0, "vn": 1.0, "ve": 0.0},
        setpoint_rate_hz=10.0,
    )
    with pytest.raises(ValueError, match="uav"):
        fr.log_step(**(good | {"uav": np.zeros(3)}))
    with pytest.raises(ValueError, match="r_psi"):
        fr.log_step(**(good | {"reward_terms": {"r_d": 0.0, "r_e": 0.0}}))
    with pytest.raises(ValueError, match="commanded"):
        fr.log_step(**(good | {"commanded": {"heading": 0.0}}))
    fr.log_step(**good)
    fr.close()
    with pytest.raises(RuntimeError, match="closed"):
        fr.log_step(**good)


def test_eval_and_replay_bad_input(tmp_path, capsys):
    assert main(["eval", "--episodes", "1", "--record", str(tmp_path / "x.txt")]) == 2
    assert ".rrd" in capsys.readouterr().err
    assert main(["eval", "--episodes", "1", "--connect", "host:notaport"]) == 2
    assert "bad viewer address" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.rrd"), "--summary"]) == 2
    assert "no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording")
    assert main(["replay", str(junk), "--summary"]) == 2
    assert "not a readable .rrd" in capsys.readouterr().err


@pytest.fixture
def rerun_server(tmp_path):
    """Rerun's own gRPC server (the bundled binary), saving all it receives to a file."""
    import socket
    import subprocess
    import time

    from mavtrack.recording.stream import viewer_executable

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    got = tmp_path / "received.rrd"
    env = {"HOME": str(tmp_path), "PATH": "/usr/bin:/bin", "RERUN_APP_ONLY": "true"}
    server = subprocess.Popen(
        [viewer_executable(), "--port", str(port), "--save", str(got)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.2)

    def received(min_bytes: int = 10_000):
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (got.exists() and got.stat().st_size > min_bytes):
            time.sleep(0.2)
        time.sleep(1.0)
        server.terminate()
        server.wait(timeout=30)
        return got

    yield port, received
    if server.poll() is None:
        server.terminate()
        server.wait(timeout=30)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_eval_connect_streams_to_a_running_rerun(rerun_server):
    port, received = rerun_server
    args = (
        "eval --task task1 --episodes 2 --steps 30 --seed 0 --allow-training-seeds "
        f"--json --connect {port}"
    )
    assert main(args.split()) == 0
    got = received()
    assert rows(got)["/ep1/distance/d"] == 30
    views = view_contents(got)
    assert views and all(views.values())


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_flight_recorder_streams_live(rerun_server):
    port, received = rerun_server
    fr, dists, _ = synthetic_flight(None, steps=20, connect=f"127.0.0.1:{port}")
    assert fr.close() is None
    got = received()
    n = rows(got)
    assert n["/flight/distance/d"] == 20 and n["/flight/events"] == 2
    _, d = read_series(got, "/flight/distance/d")
    np.testing.assert_allclose(d[:, 0], dists)
    views = view_contents(got)
    assert views and all(views.values())
