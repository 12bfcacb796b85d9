"""STEP through OpenCascade: read (shapes, edges, sharp curves), mesh, write, round trip.

read, mesh (surface triangles), write (curves -> edges.step), background (forked writer).
"""
