"""The lock-step pace's beacons: which sensor sends its final estimate at which tick whether or not it may be
s(t) (bus/clock.py, center/pace.py; the engine's own losses send the same, model/engine_delivery.py)."""

# Lock-step pace: every sensor sends its final estimate once every PACE_TICKS ticks (a beacon: whether or
# not it may be s(t)), sensor i at the ticks t = i (mod PACE_TICKS), and at each tick t the center waits
# until every sensor in sync whose beacon falls on t - PACE_TICKS has reported it.  Without it only s(t)
# paces the run: a part of the graph cut off from s(t) that is slower (rejoining, say) falls behind for
# good (`tasknet chaos`); with it no sensor in sync lags 2 PACE_TICKS (< agents/inbox.AHEAD), for
# N / PACE_TICKS more messages a tick.  Staggered, so that N / PACE_TICKS come each tick, never N at once:
# the 30 that came together every 5th tick queued before s(t)'s estimate at the center, and in a slow
# hour cost the paper scenario 6-9 % of its ticks a second (in a faster one nothing measurable;
# 2026-12-18).  A sensor that resynchronises is waited for too, at its beacon's tick, for
# center.pace.RESYNC_WAIT_S at most: it rejoins where the run waits.
PACE_TICKS = 5


def beacon_at(sensor_id: int, t: int) -> bool:
    """Lock-step: whether sensor `sensor_id` (1-based) sends its final estimate of tick t as the pace's beacon."""
    return t % PACE_TICKS == sensor_id % PACE_TICKS
