"""The wire: what every process shares about Zenoh and Rerun (keys, codec, sessions, telemetry, records)."""
