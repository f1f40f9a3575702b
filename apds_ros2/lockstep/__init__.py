"""Deterministic lockstep time: the simulator's barrier and each node's side of it."""
