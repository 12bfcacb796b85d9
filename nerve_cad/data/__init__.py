"""Training data: items from CAD models, their reader, the synthetic corpus, input clouds.

item (read one item), dataset (build items), synth (cadquery parts), sampling, views.
"""
