"""The plant process: system (1), its noise, measurements and the true state."""
