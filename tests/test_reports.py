"""agents/reports.py and center/certificate.py without a cluster: numbering, cones, completeness."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tasknet.agents.reports import STREAM, StepReports
from tasknet.bus import codec
from tasknet.bus.counters import Counters
from tasknet.bus.keys import Keys
from tasknet.bus.runtime import scenario_codec
from tasknet.center.certificate import CenterCertificate
from tasknet.model.reference import ReferenceTable


class _Node:
    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))


def _sensor(i: int, nbrs: list[int], rounds: int = 1) -> tuple[StepReports, _Node]:
    node = _Node()
    counters = Counters()
    rt = SimpleNamespace(put_now=node.put, keys=Keys("unit"), counters=counters)   # (the runtime surface it uses)
    return StepReports(rt, i, nbrs, rounds), node


def test_a_step_is_reported_once_when_it_changes_and_its_cone_names_the_report():
    reports, node = _sensor(3, [2, 4])
    for t in range(5):                           # nominal steps: nothing sent, no cone
        reports.begin(t, True, None)
        reports.summed(0, [2, 4], [])
        reports.end()
    assert not node.puts and reports.wire() is None and reports.newest == 0
    reports.begin(5, True, None)
    reports.summed(0, [2], [])                   # neighbour 4 left out: a change
    reports.end()
    reports.begin(6, True, None)
    reports.summed(0, [2], [])                   # the same again: no report
    reports.end()
    assert len(node.puts) == 1
    key, payload = node.puts[0]
    q = reports.newest
    assert key == Keys("unit").dev(3, q) and q % STREAM == 1
    assert reports.wire() == [3, q, 5]
    reports.begin(7, False, [0, 0])              # y lost, a stale tick: a change
    reports.summed(0, [2, 4], [[9, 9 * STREAM + 2, 6]])   # ... and a neighbour's cone merged in
    reports.end()
    assert len(node.puts) == 2 and reports.newest == q + 1
    assert sorted(reports.wire()) == sorted([3, q + 1, 7, 9, 9 * STREAM + 2, 6])


def test_a_restarted_sensor_numbers_a_stream_of_its_own_and_the_center_takes_both(small):
    sc = small
    keys = Keys("unit")
    dec = scenario_codec(keys, sc)
    cert = CenterCertificate(sc, ReferenceTable.build(sc.references, sc.A, sc.B), keys)
    first, node1 = _sensor(2, [1, 3], sc.L)
    second, node2 = _sensor(2, [1, 3], sc.L)      # the same sensor, restarted
    assert first.stream != second.stream
    for reports, at in ((first, 10), (second, 40)):
        reports.begin(at, False, None)
        for l in range(sc.L):
            reports.summed(l, [1], [])
        reports.end()
    for key, payload in node1.puts + node2.puts:
        cert.on_report(dec.decode(key, payload))
    # both incarnations' first reports are in, each its own stream (not a duplicate of the other)
    assert cert.realised.step(10, 1).y is False and cert.realised.step(40, 1).summed == ((0,), (0,))
    cone = second.wire()
    final = dec.decode(keys.est(2, 41, sc.L), codec.est_msg(2, 41, sc.L, np.zeros(sc.n), cone, second.newest))
    cert.on_final(final)
    cert.read(41, (1, 41))
    assert cert.missing() == []
    # a report named by a cone that has not come is missing, until it comes
    cert.on_final(dec.decode(keys.est(2, 42, sc.L), codec.est_msg(2, 42, sc.L, np.zeros(sc.n),
                                                                   [2, second.newest + 1, 41], 0)))
    cert.read(42, (1, 42))
    assert cert.missing() == [(2, second.stream, 2)]
