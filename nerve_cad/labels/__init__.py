"""Ground truth: curve values -> GT polylines -> NerVE grids (seed 000, Sec. B).

build samples the curves (gt_polyline, build_labels); voxelize turns polylines into grids.
"""
