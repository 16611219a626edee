"""The learned user model of the interface-aware map (GRU f⁻¹: raw pressure → intended action).

`dataset` reads collection files and builds windows, `runtime` infers with numpy, and
`modelfile` reads and writes model files; none of them import torch. Only `model`,
`training` and `tune` do, and only when a model is trained.
"""
