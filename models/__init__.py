"""MJCF assets and map layouts, shipped as package data (found through importlib.resources)."""
