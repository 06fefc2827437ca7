"""How a run is driven: the compiled program, the chunk loop, processes, hosts and sweeps."""
