"""Compiled kernels (numba) that accelerate queries on a leaf table; imported on first use only, so that
``import torch_causal_pc`` loads no kernel."""
