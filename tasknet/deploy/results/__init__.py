"""Run folders as data: records, the audit, replay, compare, sweeps and figures."""
