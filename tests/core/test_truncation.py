"""The compiled truncation of single-box conditionals (``ComponentSums.truncated_log_weights`` and
``truncated_bounds``) against the general per-component path, on random circuits and JPT-shaped tables,
in float64; and batches against single conditionals."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.models import ModelSpec, jpt_circuit, random_boxes
from torch_causal_pc import Event
from torch_causal_pc.queries import conditioning

from .circuits import ARM, X, Y, random_mixture, random_tree

interval = st.tuples(st.floats(-1.5, 1.5), st.floats(0.001, 2.0)).map(lambda t: (t[0], t[0] + t[1]))
SETTINGS = settings(max_examples=40, deadline=None)


def _general(table, event: Event):
    """The per-component path: truncated table with normalised weights, and log P(event)."""
    child, log_weights = conditioning._condition_on_boxes(table, event)
    log_total = torch.logsumexp(log_weights, 0)
    return conditioning._with_weights(child, log_weights - log_total), log_total


def _agree(table, box: dict) -> None:
    event = Event.from_boxes(table.variables, [[box]])
    reference, log_total = _general(table, event)
    if not torch.isfinite(log_total):
        return
    compiled, p = conditioning.conditional(table, box)
    # the general path takes a mass as a difference of cdfs over the factor's mass inside its bounds
    # (rounding ~eps / that mass); the compiled one as width x density within a knot segment
    norms = table.log_norm.exp()
    tol = 1e-14 / float(norms[norms > 0].min()) if bool((norms > 0).any()) else 1e-14
    assert math.isclose(float(p), float(log_total.exp()), rel_tol=1e-12, abs_tol=tol)
    unnormalised = (compiled.log_weights + p.log()).exp(), (reference.log_weights + log_total).exp()
    assert torch.allclose(*unnormalised, rtol=1e-12, atol=tol)
    assert torch.equal(compiled.bounds, reference.bounds)
    assert torch.equal(compiled.bound_cdf, reference.bound_cdf)  # the same arithmetic as CellTable.cdf_at
    assert torch.allclose(compiled.probs, reference.probs, rtol=1e-15, atol=0)


@SETTINGS
@given(st.one_of(random_tree(), random_mixture()), interval, interval,
       st.sampled_from([{"left"}, {"right"}, {"left", "right"}]))
def test_compiled_truncation_is_the_general_path(circuit, bx, by, arm):
    table = circuit.table
    for box in ({X: bx}, {Y: by, ARM: arm}, {X: bx, Y: by, ARM: arm}, {ARM: arm}):
        _agree(table, box)
    # a table already truncated, and one with point evidence on x (its mass: 1 where the point is inside)
    if float(circuit.probability({X: bx})) > 0:
        truncated, _ = circuit.conditional({X: bx})
        _agree(truncated, {X: (bx[0] + 0.25 * (bx[1] - bx[0]), bx[1] + 1.0), Y: by})
    at_point, _ = circuit.conditional({X: 0.3}) if float(circuit.likelihood(
        torch.tensor([[0.3, 0.0, 0.0]]), mask=torch.tensor([False, True, True]))) > 0 else (None, None)
    if at_point is not None:
        _agree(at_point, {X: bx, Y: by})


@settings(max_examples=10, deadline=None)
@given(st.sampled_from([3, 30, 200]), st.integers(0, 1000))
def test_jpt_tables_and_batches(leaves, seed):
    spec = ModelSpec(leaves, seed=seed)
    table = jpt_circuit(spec).table
    low, high = random_boxes(spec, 12, seed=seed + 1)
    low[:4, 4], high[:4, 4] = 1, 3  # some boxes restrict the symbolic columns
    low[4:8, 5], high[4:8, 5] = 0, 1
    event = Event.from_bounds(table.variables, torch.from_numpy(low), torch.from_numpy(high))
    batch, probability = conditioning.conditional_batch(table, event)
    for i in range(event.num_events):
        box = {v: (float(low[i, d]), float(high[i, d])) for d, v in enumerate(table.variables)
               if not v.is_symbolic and math.isfinite(low[i, d])}
        box.update({v: set(v.values[int(low[i, d]):int(high[i, d])]) for d, v in enumerate(table.variables)
                    if v.is_symbolic})
        _agree(table, box)
        if batch[i] is None:
            assert float(probability[i]) == 0
            continue
        single, p = conditioning.conditional(table, box)
        assert float(p) == float(probability[i])  # the same kernel, the same arithmetic
        assert torch.equal(batch[i].log_weights, single.log_weights)
        assert torch.equal(batch[i].bounds, single.bounds) and torch.equal(batch[i].bound_cdf, single.bound_cdf)
        assert torch.equal(batch[i].probs, single.probs)
    assert batch[-1] is batch[len(batch) - 1] or torch.equal(batch[-1].log_weights, batch[len(batch) - 1].log_weights)


def test_zero_probability_boxes():
    table = jpt_circuit(ModelSpec(30)).table
    far = Event.from_bounds(table.variables, torch.tensor([[200.0, -math.inf, -math.inf, -math.inf, 0, 0]]),
                            torch.tensor([[300.0, math.inf, math.inf, math.inf, 3, 4]]))
    batch, probability = conditioning.conditional_batch(table, far)
    assert float(probability[0]) == 0 and batch[0] is None
    assert torch.isinf(batch.log_weights).all()
