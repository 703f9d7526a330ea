"""Meshes, demo objects, viewpoints and cameras: the input every other family reads."""
