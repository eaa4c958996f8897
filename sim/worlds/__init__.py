"""Worlds a mission runs in (graph and physical) behind one interface, their settings, and the episode runner."""
