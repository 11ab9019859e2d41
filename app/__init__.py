"""Wiring: runtime threads, the viser console, the headless runner, the CLI and benchmarks."""
