"""The control-center process: Algorithm 1 over the bus."""
