"""The inference pipeline: scan preparation, the back end, extraction as one call.

scan (checks, outliers, frame), backend (grid -> curves), extract (points -> curves).
"""
