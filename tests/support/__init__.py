"""Helpers the tests share (and the benchmarks borrow): :mod:`support.plant` runs and flies a plant."""
