"""The commands behind ./apds: the CLI, benchmarks, soak and flood."""
