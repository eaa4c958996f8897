"""Throughput and latency measurements, each a ratio against a raw or naive baseline in the same run (not tests)."""
