"""What a role counts: one `Counters` per process, declared fields counted as `rt.counters.late += 1`, reported in
its health (bus/health.py) and kept in its records' counters.json."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(slots=True)
class Counters:
    sent: int = 0
    received: int = 0
    dropped_invalid: int = 0
    late: int = 0              # arrived after its deadline (or its tick was done): dropped
    missed: int = 0            # deadlines passed without a live sender's message (left out of that round)
    left_out_dead: int = 0     # iterates not waited for: the neighbour's liveliness token was gone
    missing_inputs: int = 0    # sensor: y(t) or tick(t) not there by the deadline (predicted without them)
    held_inputs: int = 0       # plant: u(t) not there in time, u(t-1) held
    rejoins: int = 0           # sensor: resynchronised after a restart or after falling behind
    skipped: int = 0           # sensor, realtime: ticks predicted without inputs to catch up with the wall clock
    impaired_lost: int = 0     # outgoing messages dropped by a `delay --loss` fault
    lost: int = 0              # incoming null messages: a sender's loss fault lost them (lock-step)
    failovers: int = 0         # center: s(t) was gone and another sensor was read
    open_loop: int = 0         # center: ticks predicted without any estimate
    reseeded: int = 0          # center: ... of which predicted from an estimate that came late (I23)
    reports: int = 0           # sensor: steps reported to the center as not like the one before (agents/reports.py)
    recovered: int = 0         # samples asked again from their sender after a long lock-step wait (bus/recovery.py)
    recovered_spare: int = 0   # ... whose original came meanwhile (dropped: neither late nor duplicate)
    resubscribed: int = 0      # times its subscriptions were declared anew (its waits ended only by asking)
    cut_dropped: int = 0       # sensor: neighbours' iterates of a step its scripted link cut covers (I26)
    scripted_lost: int = 0     # sensor: neighbours' iterates its scripted losses lost (taken as null messages, I27)
    duplicate: int = 0
    ignored: int = 0
    est_from: dict[int, int] = field(default_factory=dict)   # consensus iterates received, per sender id

    def iterate_from(self, sender: int) -> None:
        """One consensus iterate received from sensor `sender`."""
        self.est_from[sender] = self.est_from.get(sender, 0) + 1

    def as_dict(self) -> dict:
        return asdict(self)
