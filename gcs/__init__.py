"""Ground station and the `swarm` command line: guidance, headless simulation, metrics."""
