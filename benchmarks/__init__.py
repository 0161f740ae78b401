"""Benchmarks (not tests): `make bench` runs them and writes tables under runs/bench."""
