"""ATE_norm: a scale-free average treatment effect of a cause on an effect event.

For cause X with interventional curve tau(v) = P(E | do(X = v)) (backdoor-adjusted), ATE_norm is the mean
absolute difference of tau between two independent draws of the cause from its population distribution:

    ATE_norm(X) = E_{V, V' ~ p(x) iid} |tau(V) - tau(V')|,

the expected change in P(E) when the cause is re-drawn. It lies in [0, 1], is 0 exactly when tau is constant
on the support (no causal effect, however strongly X and E are correlated through a confounder), depends
on X only through the distribution of tau(X), and so does not change when X is rescaled, shifted or
reparametrised: causes with different units and ranges are comparable. For a binary cause with
P(X = a) = p it equals ``2 p (1 - p) |tau(a) - tau(b)|``.
"""

from __future__ import annotations

import torch
from torch import Tensor


def mean_absolute_difference(values: Tensor, mass: Tensor) -> float:
    """``sum_jk m_j m_k |v_j - v_k|`` for a discrete distribution ``mass [J]`` (normalised here) on
    ``values [J]``; entries with zero mass are ignored. O(J log J)."""
    keep = mass > 0
    v, m = values[keep], mass[keep] / mass[keep].sum()
    order = torch.argsort(v)
    v, m = v[order], m[order]
    below = torch.cumsum(m, 0) - m
    above = 1.0 - below - m
    return float(2.0 * (m * v * (below - above)).sum())


def ate_norm(profile: Tensor, marginal: Tensor) -> float:
    """ATE_norm from a cause's interventional step function ``profile [J]`` over its atoms and the
    population mass of each atom ``marginal [J]``."""
    defined = torch.isfinite(profile) & (marginal > 0)
    if not defined.any():
        return float("nan")
    return mean_absolute_difference(profile[defined], marginal[defined])
