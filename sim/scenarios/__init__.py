"""Scenario files and the families that generate them: loading, validation, generation, traps."""
