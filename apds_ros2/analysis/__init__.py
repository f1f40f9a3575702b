"""Scheduling analysis: the service-time model, the optimal schedule, experiments."""
