"""The certificate in realtime (I34): a role frozen near an event switch leaves ticks uncertified, never certified on
a bound below the truth.  Real processes, realtime at 100 ms, `--bound tight`; the small scenario's first stage
long enough that an event switch is still due after the freeze (it is due at t = 58 without faults)."""

from __future__ import annotations

import pytest

from cluster_helpers import SMALL, cluster
from tasknet.model.faults import Fault, faults_toml

pytestmark = [pytest.mark.cluster, pytest.mark.wallclock]


def _scenario(tmp_path):
    path = tmp_path / "small-long.toml"
    path.write_text(SMALL.read_text().replace("stage_lengths = [60, 80]", "stage_lengths = [120, 20]"))
    return path


def _run(tmp_path, faults: list[Fault]) -> dict:
    path = tmp_path / "faults.toml"
    path.write_text(faults_toml(faults))
    done = cluster(_scenario(tmp_path), tmp_path / "run", "--realtime", "--period", "100", "--bound", "tight",
                   faults=path).start().wait(300)
    # (faults applied: lateness is the experiment; a timeout of an uncertified tick has f = inf, null in the summary)
    assert done.outcome in ("complete", "overloaded"), (done.reason, done.stderr)
    cert = done.summary["certificate"]
    assert cert["bound"] == "tight"
    assert cert["chi_violations"] == 0 and cert["phi_violations"] == 0, cert["first_violation"]
    assert cert["unsafe_switches"] == 0
    assert all(s["inside"] for s in cert["switches"] if s["cause"] == "event")
    real = cert["realised"]
    assert real["chi_violations"] == 0 and real["phi_violations"] == 0
    return done.summary


def test_a_frozen_center_certifies_no_tick_on_a_bound_below_the_truth(tmp_path):
    """Frozen 2 s (20 ticks) at 40: the plant holds u meanwhile and the x(t) sent to the center are lost with its
    link; after it resumes the center asks for them and for every sensor's newest report number, and certifies
    nothing until it has them (the ticks it could not certify are counted)."""
    s = _run(tmp_path, [Fault(40, "freeze", "center", for_s=2.0)])
    assert s["certificate"]["uncertified_ticks"] >= 15
    assert s["messages"]["plant"]["held_inputs"] >= 10


def test_a_frozen_plant_and_a_frozen_s_t_certify_no_tick_on_a_bound_below_the_truth(tmp_path):
    """The plant frozen 2 s at 30 (no x(t) meanwhile: uncertified), then s(t) = sensor 2 frozen 2 s at 70 (the
    center reads its backup or predicts open loop, and bounds that)."""
    s = _run(tmp_path, [Fault(30, "freeze", "plant", for_s=2.0), Fault(70, "freeze", "sensor/2", for_s=2.0)])
    assert s["certificate"]["uncertified_ticks"] >= 1
    assert s["messages"]["center"]["open_loop"] + s["messages"]["center"]["failovers"] >= 5
