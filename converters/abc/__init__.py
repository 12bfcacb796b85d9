"""The ABC dataset's formats: features YAML and OBJ (load, write) and their agreement.

load (read a model: the public face of records, yaml_read, curves, files), write (a
synthetic model in ABC's layout: the face of write_mesh, write_records, write_check), agreement
(YAML vs STEP).
"""
