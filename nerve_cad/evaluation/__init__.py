"""Figures: curve and grid metrics, round trips, dataset evaluation, previews.

metrics (Chamfer, Hausdorff), roundtrip (curves vs source), evaluate (items), paired (two
evaluations item by item), preview (PNG).
"""
