"""Training data: items from CAD models, their reader, the synthetic corpus, input clouds.

item (read one item), dataset (build items), synth (cadquery parts; synth_miss: the real-misses
mix, synth_common: what both mixes share), sampling, views.
"""
