"""The simulated actor and sensor (`--source sim`)."""
