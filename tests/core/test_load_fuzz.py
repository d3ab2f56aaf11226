"""load() on damaged files: byte flips, truncations, and structured mutations of a valid file's JSON header and
of its tensors, for a unit-DAG file and a leaf-table file. Every outcome is either a ModelFileError or a circuit
that passes its own validation and answers queries finitely, each example within a deadline, and the whole
run within a memory bound (the process's peak resident size grows by less than MEMORY_BOUND)."""

from __future__ import annotations

import collections
import json
import math
import os
import resource
from datetime import timedelta

import numpy as np
import pandas as pd
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.torch import load, save

from torch_causal_pc import LeafTable, ModelFileError, fit_jpt
from torch_causal_pc import load as load_model
from torch_causal_pc.lowering.layered import LayeredCircuit
from torch_causal_pc.queries.conditioning import ZeroProbabilityError

from .circuits import random_mixture, random_tree

# FUZZ_EXAMPLES=2000 pytest --hypothesis-profile=explore tests/core/test_load_fuzz.py: a longer, fresh run
FUZZ = settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", "40")), deadline=timedelta(seconds=10),
                suppress_health_check=[HealthCheck.too_slow])
OUTCOMES: collections.Counter = collections.Counter()
MEMORY_BOUND = 1 << 30  # bytes of peak resident size the whole fuzz run may add


def _model() -> torch.nn.Module:
    rng = np.random.default_rng(0)
    frame = pd.DataFrame({"x": rng.uniform(0, 1, 300), "arm": rng.choice(["left", "right", "up"], 300)})
    frame["z"] = np.where(frame.x > 0.5, 1.0, 0.0) + rng.normal(0, 0.1, 300)
    return fit_jpt(frame, features=["x", "arm"], min_samples_leaf=40)


class Files(tuple):
    """(originals by kind, scratch path, peak resident bytes at the start); shown briefly in reports."""

    def __repr__(self) -> str:
        return "files"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The bytes of a valid unit-DAG file and of a valid leaf-table file (with a routing tree), and a scratch
    path to write mutations to."""
    directory = tmp_path_factory.mktemp("fuzz")
    model = _model()
    model.save(directory / "units.safetensors")
    model.table.save(directory / "table.safetensors")
    assert model.table.routing is not None
    return Files(({"units": (directory / "units.safetensors").read_bytes(),
                   "table": (directory / "table.safetensors").read_bytes()},
                  directory / "mutated.safetensors", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024))


def _check_outcome(path, data: bytes) -> str:
    outcome = _outcome(path, data)
    OUTCOMES[outcome] += 1
    return outcome


def _outcome(path, data: bytes) -> str:
    path.write_bytes(data)
    try:
        circuit = load_model(path)
    except ModelFileError as err:
        assert str(path) in str(err)  # names the file
        return "refused"
    if isinstance(circuit, LeafTable):
        circuit.validate()
    evaluator = circuit.evaluator()  # compiles a unit DAG, checking its parameters
    if isinstance(evaluator, LeafTable):
        evaluator.validate()
    whole = circuit.probability({})
    assert torch.isfinite(whole).all() and abs(float(whole) - 1) < 1e-6
    first = circuit.variables[0]
    box = {first: {first.values[0]}} if first.is_symbolic else {first: (-1e300, 0.5)}
    p = float(circuit.probability(box))
    assert 0.0 <= p <= 1.0 + 1e-9
    if not isinstance(evaluator, LayeredCircuit):
        rows = circuit.sample(8, torch.Generator().manual_seed(0))
        ll = circuit.log_likelihood(rows)
        assert not torch.isnan(ll).any() and not (ll == math.inf).any()
    return "loaded"


def _split(data: bytes) -> tuple[dict, bytes]:
    size = int.from_bytes(data[:8], "little")
    return json.loads(data[8 : 8 + size]), data[8 + size :]


def _join(header: dict, body: bytes) -> bytes:
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    return len(text).to_bytes(8, "little") + text + body


def _check_memory(start: int) -> None:
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - start < MEMORY_BOUND


KINDS = pytest.mark.parametrize("kind", ["units", "table"])


@KINDS
@FUZZ
@given(flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=6))
def test_byte_flips(files, kind, flips):
    originals, path, start = files
    data = bytearray(originals[kind])
    for where, mask in flips:
        data[int(where * len(data))] ^= mask
    _check_outcome(path, bytes(data))
    _check_memory(start)


@KINDS
@FUZZ
@given(keep=st.floats(0, 1, exclude_max=True))
def test_truncations(files, kind, keep):
    originals, path, start = files
    data = originals[kind]
    assert _check_outcome(path, data[: int(keep * len(data))]) == "refused"
    _check_memory(start)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.sampled_from([0, 1, -1, 2, 10**9])
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=6) | st.sampled_from(["n0.probs", "F64"]),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=6,
)


def _mutate(draw, value):
    """``value`` (JSON) with one element somewhere inside replaced, removed or duplicated."""
    containers = []

    def walk(item):
        if isinstance(item, (dict, list)) and item:
            containers.append(item)
            for child in (item.values() if isinstance(item, dict) else item):
                walk(child)

    walk(value)
    if not containers:
        return draw(JSON_VALUES)
    target = containers[draw(st.integers(0, len(containers) - 1))]
    keys = list(target) if isinstance(target, dict) else list(range(len(target)))
    key = keys[draw(st.integers(0, len(keys) - 1))]
    action = draw(st.sampled_from(["replace", "replace", "nudge", "remove", "duplicate"]))
    if action == "remove":
        del target[key]
    elif action == "duplicate" and isinstance(target, list):
        target.insert(key, json.loads(json.dumps(target[key])))
    elif action == "nudge" and isinstance(target[key], (int, float)) and not isinstance(target[key], bool):
        target[key] = target[key] + draw(st.sampled_from([-1, 1, 2, -100, 1000]))
    else:
        target[key] = draw(JSON_VALUES)
    return value


@KINDS
@FUZZ
@given(data=st.data())
def test_header_mutations(files, kind, data):
    originals, path, start = files
    header, body = _split(originals[kind])
    if data.draw(st.booleans()):  # the circuit's structure (JSON inside the metadata)
        structure = json.loads(header["__metadata__"]["structure"])
        header["__metadata__"]["structure"] = json.dumps(_mutate(data.draw, structure))
    else:  # the safetensors header itself: dtypes, shapes, offsets, names
        _mutate(data.draw, header)
    _check_outcome(path, _join(header, body))
    _check_memory(start)


TENSOR_VALUES = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -1e308, 2.0, 0.5, 1e-300, 7.0]


@KINDS
@FUZZ
@given(data=st.data())
def test_tensor_mutations(files, kind, data):
    originals, path, start = files
    header, _ = _split(originals[kind])
    tensors = load(originals[kind])
    name = data.draw(st.sampled_from(sorted(tensors)))
    tensor = tensors[name]
    action = data.draw(st.sampled_from(["set", "set", "set", "flip", "shape", "dtype", "drop", "scale"]))
    if action == "set" and tensor.numel():
        flat = tensor.reshape(-1).clone()
        for _ in range(data.draw(st.integers(1, 3))):
            index = data.draw(st.integers(0, flat.numel() - 1))
            value = data.draw(st.sampled_from(TENSOR_VALUES))
            if flat.is_floating_point():
                flat[index] = value
            elif flat.dtype == torch.bool:
                flat[index] = not bool(flat[index])
            else:
                flat[index] = data.draw(st.integers(-3, 3 + int(flat.abs().max())))
        tensor = flat.reshape(tensor.shape)
    elif action == "flip" and tensor.dim():
        tensor = tensor.flip(data.draw(st.integers(0, tensor.dim() - 1)))
    elif action == "shape":
        tensor = tensor.reshape(-1)[: max(tensor.numel() - data.draw(st.integers(0, 3)), 0)]
    elif action == "dtype":
        tensor = tensor.to(data.draw(st.sampled_from([torch.float32, torch.float64, torch.int64, torch.bool,
                                                      torch.float16])))
    elif action == "drop":
        tensors.pop(name)
        tensor = None
    elif action == "scale" and tensor.is_floating_point():
        tensor = tensor * data.draw(st.sampled_from([2.0, 0.5, -1.0, 1e300]))
    if tensor is not None:
        tensors[name] = tensor.contiguous()
    _check_outcome(path, save(tensors, metadata=header["__metadata__"]))
    _check_memory(start)


def test_the_fuzz_run_loaded_some_mutations():
    # mutations that keep a file valid (a changed weight that still sums to 1, a flipped bit in a value) load:
    # the fuzz exercises the loaded path as well as the refusals (run after the fuzz tests above)
    assert OUTCOMES["loaded"] > 0 and OUTCOMES["refused"] > 0, OUTCOMES


def test_the_unmutated_files_load(files):
    originals, path, _ = files
    assert _check_outcome(path, originals["units"]) == "loaded"
    assert _check_outcome(path, originals["table"]) == "loaded"


@settings(max_examples=25, deadline=None)
@given(circuit=st.one_of(random_tree(), random_mixture()))
def test_compiled_tables_and_their_conditionals_pass_validation(circuit):
    table = circuit.table
    table.validate()
    x = circuit.variables[0]
    for evidence in ({x: (-0.5, 0.5)}, {x: 0.1}, {circuit.variables[2]: {"left"}}):
        try:
            conditional, _ = table.conditional(evidence)
        except ZeroProbabilityError:  # random circuits may put no mass there
            continue
        conditional.validate()
    table.marginal([x]).validate()
