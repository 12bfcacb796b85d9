"""Converters: the only door to foreign formats and kernels.

STEP and OCC (step, occ), ABC features YAML and OBJ (abc), point files (points), FreeCAD.

``NERVE_CAD`` marks this package as nerve-cad's: the top-level name ``converters`` is
generic, and ``nerve_cad.cli`` refuses to run when another distribution's ``converters``
shadows this one (docs/design.md, "Package names").
"""

#: The marker ``nerve_cad.cli`` checks.
NERVE_CAD = True
