"""Viewpoint quality measures: the formulas and the registry of their names."""
