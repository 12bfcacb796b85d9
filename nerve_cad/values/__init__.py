"""Values between stages: curve values, grids and graphs, the normalising frame.

Plain numpy dataclasses every room passes on (curves, grid, frame); no logic of a stage.
"""
