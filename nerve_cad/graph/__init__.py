"""The grid as a graph: NerveGrid -> PWL graph (pwl) -> refined graph (refine: reconnect, prune,
multipath).

Tracing, merging and the paper's refinement passes, before fitting (fit/).
"""
