"""Scenario (mission) files: schema, loader and the built-in scenarios."""
