"""Everything that starts processes or touches files: CLI, launcher, records, figures."""
