"""Converters: the only door to foreign formats and kernels.

By format: step/ (read with edges, curves, topology; mesh, write, background, roundtrip),
abc/ (load with records, yaml_read, curves, files; write, agreement),
points (point and mesh files; pcd), nerve_official (the official code's pickles), freecad; OCC
helpers (occ); across formats: part_mesh, scansim (simulated scans), cad_model (ModelReader).

``NERVE_CAD`` marks this package as nerve-cad's: the top-level name ``converters`` is
generic, and ``nerve_cad.cli`` refuses to run when another distribution's ``converters``
shadows this one (docs/design.md, "Package names").
"""

#: The marker ``nerve_cad.cli`` checks.
NERVE_CAD = True
