"""The sensor process: Algorithm 2 over the bus."""
