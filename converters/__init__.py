"""Converters: the only door to foreign formats and kernels.

STEP and OCC (step, occ), ABC features YAML and OBJ (abc), point files (points), FreeCAD.
"""
