"""Garbage on the link (issue 18 §2), over real loopback UDP: a ``mavtrack sim`` process
pushes through the harness proxy to a ``mavtrack fly --udp`` process; once fly tracks,
the proxy's socket (the address fly talks to) also sends it 10,000 hostile datagrams/s
(:mod:`sim.mavlink.flood`) for 2 s of wall time. fly keeps the vehicle, keeps streaming
setpoints and deciding every step, and counts what it dropped. Before the per-datagram
parse (pymavlink's stream parser and its decode of every frame) both floods made fly
enter its heartbeat-lost failsafe. The 10-s figures are ``tools/bench_fly.py --flood``'s
(docs/fly.md)."""

from __future__ import annotations

import os

import pytest
from fly_harness import Flight

from sim.mavlink.flood import Flooder

pytestmark = pytest.mark.timeout(120)

SPEEDUP = float(os.environ.get("MAVTRACK_FLY_TEST_SPEEDUP", "10"))
RATE = 10_000.0
"""Datagrams per wall second."""
FLOOD_S = 2.0
"""Wall seconds of flood, from 1 vehicle second after the tracking start."""
STEPS = int((1.0 + FLOOD_S + 0.5) * SPEEDUP) + 5


@pytest.mark.parametrize("kind", ["random", "framed"])
def test_fly_keeps_the_vehicle_and_tracks_under_a_flood(kind):
    fl = Flight(speedup=SPEEDUP)
    try:
        fl.start_fly("--takeoff", "--alt", "10", "--steps", str(STEPS), "-q")
        fl.proxy.wait_tracking(1.0)
        flooder = Flooder(fl.proxy.ctl_side, ("127.0.0.1", fl.ctl_port), RATE, FLOOD_S, kind)
        flooder.start()
        flooder.join()
        st = flooder.stats
        assert st.rate > 0.5 * RATE, f"the injector reached only {st.rate:.0f}/s"
        code, data, err = fl.wait_fly()
        flight = data.get("flights", [{}])[0]
        assert code == 0, (flight.get("reason"), err[-2000:])
        assert flight["reason"] == f"completed {STEPS} steps" and flight["decisions"] >= STEPS
        assert "heartbeat-lost" not in flight["failsafe_entries"]
        assert not [e for e in flight["events"] if "does not follow" in e["text"]]
        # setpoints kept streaming to the vehicle during the flood (20 Hz of vehicle time)
        during = [s for s in fl.proxy.setpoints() if st.started <= s.wall <= st.ended]
        expected = st.duration_s * SPEEDUP * 20.0
        assert len(during) >= 0.7 * expected, (len(during), expected)
        # what it dropped is counted (the kernel may drop some before fly reads them)
        link = flight["link"]
        dropped = (
            link["garbage_datagrams"] if kind == "random" else link["filtered"] + link["bad_crc"]
        )
        assert 0.5 * st.sent <= dropped and link["datagrams"] >= dropped
    finally:
        fl.close()
