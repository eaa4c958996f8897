"""Worlds that execute supervisory actions: scenarios, traps, the graph and MuJoCo executors, runners."""
