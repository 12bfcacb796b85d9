"""STEP through OpenCascade: read (shapes, edges, sharp curves), mesh, write, round trip.

read (the public face of edges, curves, topology), mesh (surface triangles), write
(curves -> edges.step), background (forked writer).
"""
