"""The paper's mathematics: pure numpy, no Zenoh, no Rerun, no processes."""
