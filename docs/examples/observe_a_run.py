"""Read a running cluster live from your own code: print each switch, and the estimation error of s(t) every
100 ticks, as the center publishes them.

    tasknet up paper &                                  # (or any running cluster, secured or not)
    .venv/bin/python docs/examples/observe_a_run.py     # the newest running cluster under runs/

It connects with the run's read-only `observer` identity (deploy/observe.py): it can subscribe to what the
roles publish and can send nothing any role would act on.
"""

import sys

import numpy as np

import tasknet

x_now = None
for obs in tasknet.observe(sys.argv[1] if len(sys.argv) > 1 else None, kinds=("x", "status", "switch", "left")):
    if obs.kind == "x":
        x_now = (obs.t, obs.body["x"])
    elif obs.kind == "status" and obs.t % 100 == 0 and x_now and x_now[0] == obs.t:
        error = np.linalg.norm(obs.body["xhat_s"] - x_now[1])
        print(f"t={obs.t}: eta {obs.body['eta']}, s(t) = sensor {obs.body['s']}, ||xhat_s - x|| = {error:.3g}")
    elif obs.kind == "switch":
        print(f"t={obs.t}: switch to eta {obs.body['eta'] + 1} (f = {obs.body['f']:.3g})")   # (status: eta at t)
    elif obs.kind == "left":
        print(f"{obs.role} left the run")
