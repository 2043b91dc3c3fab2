"""Run the paper scenario as a cluster (about a minute), break it while it runs, and read what happened.

    .venv/bin/python docs/examples/break_a_link.py

Each step is what a user would type in another terminal (tasknet pause, tasknet cut, ...), as methods.
"""

from tasknet import Cluster

with Cluster("paper", out="runs/example-break-a-link") as net:
    net.until(tick=300)
    print(net.sensor(3).pause())          # its neighbours leave it out
    print(net.link(1, 2).cut())           # each end leaves the other out
    net.until(tick=600)
    print(net.sensor(3).resume())         # it rejoins, seeded by its neighbours
    print(net.link(1, 2).heal())
    result = net.wait()

cert = result.summary["certificate"]
print(f"outcome {result.outcome} (exit {result.exit_code}), {result.trace.num_rows} ticks")
print(f"switches: {[(s['t'], s['cause']) for s in result.summary['switches']]}")
print(f"certificate: {cert['unsafe_switches']} unsafe switches; the sound bound violated on "
      f"{cert['realised']['chi_violations']} ticks")
print(f"final estimation error {result.summary['errors']['estimation_final']:.3g}")
