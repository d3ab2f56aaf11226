"""Bad input gets a typed error that names the culprit, and nothing is silently clipped."""

import math

import numpy as np
import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    DiracLeaf,
    Event,
    EventError,
    InvalidDataError,
    InvalidParameterError,
    ModelFileError,
    ProductUnit,
    ShapeError,
    StructureError,
    SumUnit,
    Symbolic,
    UniformLeaf,
    VariableError,
    load,
    union,
)
from torch_causal_pc.queries.conditioning import ZeroProbabilityError

from .circuits import ARM, X, Y, two_leaf_tree


def test_non_increasing_edges_named():
    from torch_causal_pc import IntervalLeaf

    with pytest.raises(InvalidParameterError, match=r"'x'.*edges\[1\]"):
        IntervalLeaf(X, [0, 1, 1], [0.5, 0.5])


@pytest.mark.parametrize(
    "probs, message",
    [
        ([-0.1, 1.1], "negative"),
        ([0, 0], "all zero"),
        ([0.5], "2 entries"),
        ([math.inf, 1.0], "finite"),
        ([math.nan, 1.0], "finite"),
        ((1e308, 1e308), "finite"),  # a sum that overflows: not normalisable
    ],
)
def test_bad_weights(probs, message):
    with pytest.raises(InvalidParameterError, match=message):
        CategoricalLeaf(ARM, probs)
    with pytest.raises(InvalidParameterError, match=message):
        CategoricalLeaf(ARM, torch.tensor(probs, dtype=torch.float64))


@pytest.mark.parametrize("weights", [[1, 3], (0.25, 0.75), [True, 3], [torch.tensor(1.0), 3.0]])
def test_weights_of_plain_numbers_and_tensors_normalise_alike(weights):
    expected = torch.tensor([0.25, 0.75], dtype=torch.float64)
    assert torch.equal(CategoricalLeaf(ARM, weights).probs, expected)


def test_nan_parameters():
    with pytest.raises(InvalidParameterError, match="finite"):
        UniformLeaf(X, 0, math.nan)


def test_smoothness_and_decomposability_name_the_child():
    with pytest.raises(StructureError, match="child 1 differs from child 0 in variables \\['x', 'y'\\]"):
        SumUnit([UniformLeaf(X, 0, 1), UniformLeaf(Y, 0, 1)], [0.5, 0.5])
    with pytest.raises(StructureError, match="children 0 and 1 share 'x'"):
        ProductUnit([UniformLeaf(X, 0, 1), UniformLeaf(X, 1, 2)])


def test_leaf_variable_kinds():
    with pytest.raises(VariableError):
        CategoricalLeaf(X, [1.0])
    with pytest.raises(VariableError):
        UniformLeaf(ARM, 0, 1)
    with pytest.raises(VariableError, match="duplicate"):
        Symbolic("s", ["a", "a"])


def test_data_errors_name_row_and_variable():
    tree = two_leaf_tree()
    with pytest.raises(ShapeError, match=r"\[B, 3\]"):
        tree.log_likelihood(torch.zeros(4, 2))
    rows = torch.zeros(4, 3, dtype=torch.float64)
    rows[2, 1] = math.nan
    with pytest.raises(InvalidDataError, match="row 2, variable 'y'"):
        tree.log_likelihood(rows)
    rows[2, 1], rows[3, 2] = 0.0, 2.0
    with pytest.raises(VariableError, match="row 3.*'arm'"):
        tree.log_likelihood(rows)
    with pytest.raises(ShapeError, match="bool"):
        tree.log_likelihood(torch.zeros(1, 3), mask=torch.zeros(3))


@pytest.mark.parametrize("value", [math.inf, -math.inf])
def test_infinite_entries_are_refused_like_nan(value):
    tree = two_leaf_tree()
    rows = torch.tensor([[0.25, 0.5, 0.0], [0.25, value, 1.0]], dtype=torch.float64)
    with pytest.raises(InvalidDataError, match=r"row 1, variable 'y': -?inf is not finite"):
        tree.log_likelihood(rows)
    with pytest.raises(InvalidDataError, match="variable 'y'"):
        tree.conditional_probability({X: (0.0, 1.0)}, rows, torch.tensor([False, True, False]))
    assert torch.isfinite(tree.log_likelihood(rows, mask=torch.tensor([False, True, False]))).all()


def test_huge_finite_values_are_valid_data():
    # their sum overflows to inf, which the quick validity test must not take for a non-finite entry
    rows = torch.tensor([[1e308, 1e308, 0.0], [0.25, -1e308, 1.0]], dtype=torch.float64)
    got = two_leaf_tree().log_likelihood(rows)
    assert torch.isinf(got[0]) and torch.isinf(got[1])  # outside the support, but no error
    with pytest.raises(VariableError, match="row 1.*'arm'"):
        two_leaf_tree().log_likelihood(torch.tensor([[1e308, 1e308, 0.0], [0.2, 0.5, 0.5]], dtype=torch.float64))


def test_nan_is_fine_where_masked():
    tree = two_leaf_tree()
    rows = torch.tensor([[0.25, math.nan, 0.0]], dtype=torch.float64)
    got = tree.log_likelihood(rows, mask=torch.tensor([False, True, False])).exp()
    assert float(got) == pytest.approx(0.4 * 0.6 * 0.2)


def test_event_errors():
    tree = two_leaf_tree()
    with pytest.raises(EventError, match="'x': empty interval"):
        tree.probability({X: (1.0, 0.5)})
    with pytest.raises(EventError, match="value set of 'arm' is empty"):
        tree.probability({ARM: set()})
    with pytest.raises(VariableError, match="'up' is not a value of 'arm'"):
        tree.probability({ARM: {"up"}})
    with pytest.raises(VariableError, match="unknown variable 'z'"):
        tree.probability({"z": (0, 1)})
    with pytest.raises(EventError, match="overlap"):
        tree.probability(union({X: (0, 1)}, {X: (0.5, 2)}))
    with pytest.raises(EventError, match="point"):
        tree.probability({X: 0.3})
    with pytest.raises(ZeroProbabilityError):
        tree.conditional({X: (5, 6)})
    with pytest.raises(EventError, match="'x' is continuous: give an interval .*not a set"):
        tree.probability({X: {0.2, 0.6}})  # (a set has no order: it is not an interval)
    with pytest.raises(VariableError, match="True is neither a value nor a code of 'arm'"):
        tree.probability({ARM: {True}})
    with pytest.raises(ShapeError, match="numpy array of dtype object"):
        tree.log_likelihood(np.array([[0.25, 0.5, "left"]], dtype=object))


@pytest.mark.parametrize("value", [np.float32(0.25), np.int64(1), np.float64(0.25)])
def test_numpy_scalars_are_point_evidence(value):
    tree = two_leaf_tree()
    _, density = tree.conditional({X: value})
    assert float(density) == pytest.approx(float(tree.marginal([X]).log_likelihood(
        torch.tensor([[float(value)]], dtype=torch.float64)).exp()))
    assert float(tree.probability({ARM: np.int64(0)})) == pytest.approx(float(tree.probability({ARM: {"left"}})))


def test_foreign_and_corrupt_files(tmp_path):
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(ModelFileError, match="not a torch-causal-pc model"):
        load(foreign)
    path = tmp_path / "model.safetensors"
    two_leaf_tree().save(path)
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(ModelFileError, match=str(path.name)):
        load(path)
    with pytest.raises(ModelFileError):
        load(tmp_path / "missing.safetensors")


def test_tampered_parameters_fail_the_constructors(tmp_path):
    from safetensors.torch import load_file, save_file

    path = tmp_path / "model.safetensors"
    two_leaf_tree().save(path)
    tensors = load_file(str(path))
    from safetensors import safe_open

    with safe_open(str(path), "pt") as handle:
        metadata = handle.metadata()
    key = next(k for k in tensors if k.endswith(".edges"))
    tensors[key] = tensors[key].flip(0)
    save_file(tensors, str(path), metadata=metadata)
    with pytest.raises(ModelFileError, match="increase strictly"):
        load(path)


@pytest.mark.parametrize("n", [-1, 2.0, True, "3", None])
def test_sample_count_must_be_a_non_negative_int(n):
    with pytest.raises(InvalidParameterError, match=f"n, the number of samples, must be a non-negative int, got {n!r}"):
        two_leaf_tree().sample(n)
    assert two_leaf_tree().sample(0).shape == (0, 3)


def test_sum_weights_must_be_given():
    with pytest.raises(InvalidParameterError, match="SumUnit weights must be numbers, got None"):
        SumUnit([UniformLeaf(X, 0, 1)], None)
    with pytest.raises(InvalidParameterError, match="SumUnit weights must be numbers"):
        SumUnit([UniformLeaf(X, 0, 1)], "heavy")


@pytest.mark.parametrize("spec", [(0, 1), (-math.inf, math.inf), ("left", "right")])
def test_a_tuple_on_a_symbolic_variable_is_not_read_as_codes(spec):
    with pytest.raises(EventError, match="'arm' is symbolic: give its values as a set or list of names"):
        two_leaf_tree().probability({ARM: spec})


@pytest.mark.parametrize("spec", [{-math.inf}, {math.nan}, {0.5}, [1e308]])
def test_non_codes_in_a_symbolic_value_set_name_the_variable(spec):
    with pytest.raises(VariableError, match="'arm'"):
        two_leaf_tree().probability({ARM: spec})


def test_documented_symbolic_event_forms_still_work():
    tree = two_leaf_tree()
    p_left = float(tree.probability({ARM: {"left"}}))
    assert p_left == pytest.approx(0.4 * 0.2 + 0.6 * 0.2)
    assert float(tree.probability({ARM: "left"})) == p_left
    assert float(tree.probability({"arm": ["left"]})) == p_left
    assert float(tree.probability({ARM: {0}})) == p_left  # a code in place of its name
    assert float(tree.probability({ARM: frozenset({"left", "right"})})) == pytest.approx(1.0)
    assert float(tree.conditional({ARM: "left"})[1]) == pytest.approx(p_left)
    with pytest.raises(EventError, match="'arm' is symbolic: give a value name or a set or list"):
        tree.probability({ARM: 0.5})


def test_an_in_place_negative_weight_is_refused_at_the_next_query_naming_the_unit():
    tree = two_leaf_tree()
    assert float(tree.probability({X: (0, 1)})) == pytest.approx(0.4)
    tree.weights[0] = -5
    with pytest.raises(InvalidParameterError, match=r"SumUnit root: its weights have negative entries: \[-5.0, 0.6\]"):
        tree.probability({X: (0, 1)})
    tree.weights.copy_(torch.tensor([0.5, 0.5]))  # a valid edit is taken
    assert float(tree.probability({X: (0, 1)})) == pytest.approx(0.5)
    tree.weights[1] = 2.0  # no longer sums to 1: P would exceed 1
    with pytest.raises(InvalidParameterError, match="sum to 2.5, not 1"):
        tree.probability({X: (0, 1)})


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.children_units[1].children_units[2].probs.__setitem__(0, -1.0),
     r"CategoricalLeaf over 'arm' root.children\[1\].children\[2\]: its probs have negative entries"),
    (lambda t: t.children_units[0].children_units[0].probs.__setitem__(0, math.nan),
     r"IntervalLeaf over 'x' root.children\[0\].children\[0\]: its probs are not all finite"),
    (lambda t: t.children_units[0].children_units[0].edges.__setitem__(1, 5.0),
     r"IntervalLeaf over 'x' root.children\[0\].children\[0\]: its edges do not increase strictly"),
    (lambda t: t.children_units[0].children_units[1].probs.mul_(3.0),
     r"root.children\[0\].children\[1\]: its probs sum"),
])
def test_in_place_leaf_edits_are_checked_by_compile_and_by_the_layered_evaluator(monkeypatch, edit, message):
    import torch_causal_pc.lowering.compile as compile_module

    tree = two_leaf_tree()
    tree.log_likelihood(torch.tensor([[0.2, 0.5, 0.0]]))
    edit(tree)
    with pytest.raises(InvalidParameterError, match=message):
        tree.log_likelihood(torch.tensor([[0.2, 0.5, 0.0]]))
    monkeypatch.setattr(compile_module, "MAX_COMPONENTS", 1)  # the layered evaluator reads them too
    tree.invalidate()
    with pytest.raises(InvalidParameterError, match=message):
        tree.log_likelihood(torch.tensor([[0.2, 0.5, 0.0]]))


def test_an_in_place_dirac_value_must_stay_finite():
    circuit = ProductUnit([DiracLeaf(X, 0.5), UniformLeaf(Y, 0, 1)])
    circuit.children_units[0].value.fill_(math.nan)
    with pytest.raises(InvalidParameterError, match="DiracLeaf over 'x' root.children\\[0\\]: its point value"):
        circuit.probability({Y: (0, 1)})
    assert Continuous("a") == Continuous("a")


# -- model files: a tampered table or unit file is refused naming the file and what is wrong ------------------
def _routed_model():
    import numpy as np
    import pandas as pd

    from torch_causal_pc import fit_jpt

    rng = np.random.default_rng(1)
    frame = pd.DataFrame({"x": rng.uniform(0, 1, 400), "arm": rng.choice(["left", "right", "up"], 400)})
    frame["z"] = np.where((frame.x > 0.5) & (frame.arm == "left"), 1.0, 0.0) + rng.normal(0, 0.1, 400)
    return fit_jpt(frame, features=["x", "arm"], min_samples_leaf=40)


def _tamper(path, edit_tensors=None, edit_structure=None):
    """Rewrites the model file at ``path`` with ``edit_tensors(tensors)`` / ``edit_structure(structure)``
    applied (each edits in place)."""
    import json

    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    tensors = {k: v.clone() for k, v in load_file(str(path)).items()}
    with safe_open(str(path), "pt") as handle:
        metadata = handle.metadata()
    structure = json.loads(metadata["structure"])
    if edit_tensors is not None:
        edit_tensors(tensors)
    if edit_structure is not None:
        edit_structure(structure)
    metadata["structure"] = json.dumps(structure)
    save_file(tensors, str(path), metadata=metadata)


def _set(name, index, value):
    def edit(tensors):
        tensors[name][index] = value
    return edit


def _scale_cdf(tensors):
    tensors["cdf"] *= 0.9


def _reverse_bounds(tensors):
    tensors["bounds"][0, 0] = torch.tensor([1.0, 0.0], dtype=torch.float64)


def _point_far_away(tensors):
    tensors["point"][0], tensors["point_value"][0] = True, 5.0


def _first_split_child_backwards(tensors):
    tensors["routing.child"][1, 0] = 0


def _shift_threshold(tensors):
    tensors["routing.thresholds"][0, 0] += 0.05  # the split moves: a component leaves its routed region


def _shorter_weights(tensors):
    tensors["log_weights"] = tensors["log_weights"][:-1].clone()


def _float_lut(tensors):
    tensors["routing.lut"] = tensors["routing.lut"].double()


TABLE_TAMPERING = [
    (_set("log_weights", 0, math.nan), "log_weights: holds NaN"),
    (_set("log_weights", 0, math.inf), "log_weights: holds NaN or \\+inf"),
    (_set("log_weights", 0, 0.0), "log_weights: the weights sum to"),
    (_set("probs", (0, 0, 0), -0.1), "probs: holds NaN, infinite or negative"),
    (_set("probs", (0, 0, 0), 0.9), "probs: 'arm', component 0: the probabilities do not sum to 1"),
    (_set("probs", (0, 0, 0), math.nan), "probs: holds NaN"),
    (_reverse_bounds, "bounds: hold NaN or a low bound above its high bound"),
    (_set("bounds", (0, 0, 0), math.nan), "bounds"),
    (_set("edges", (0, 0, 1), -5.0), "edges: decrease"),
    (_set("edges", (0, 0, 0), math.inf), "edges: not finite"),
    (_set("cdf", (0, 0, 1), 2.0), "cdf"),
    (_set("cdf", (0, 0, 0), -0.25), "cdf: must start at 0 and end at 1"),
    (_scale_cdf, "cdf: must start at 0 and end at 1"),
    (_point_far_away, "point_value: the point of column slot 0 lies outside"),
    (_set("point_value", 1, math.nan), "point_value: holds NaN"),
    (_set("routing.child", (0, 0), 100), "routing.child"),
    (_first_split_child_backwards, "routing.child"),
    (_set("routing.lut", (0, 0), 7), "routing.lut names child slots outside"),
    (_set("routing.column", 0, 9), "routing.column names columns outside"),
    (_set("routing.thresholds", (0, 0), math.nan), "routing.thresholds"),
    (_shift_threshold, "routing: component .* outside the region the routing tree sends to it"),
    (_shorter_weights, "routing arrays .* do not describe .* splits over"),
    (_float_lut, "routing.lut must be an integer or bool tensor"),
]


@pytest.mark.parametrize("edit, message", TABLE_TAMPERING)
def test_tampered_table_files_are_refused_naming_the_tensor(tmp_path, edit, message):
    path = tmp_path / "table.safetensors"
    model = _routed_model()
    model.table.save(path)
    load(path).validate()  # untouched, it loads and validates
    _tamper(path, edit)
    with pytest.raises(ModelFileError, match=message) as info:
        load(path)
    assert str(path) in str(info.value)


def _routing_sizes(depth=None, root=None):
    def edit(structure):
        if depth is not None:
            structure["routing"]["depth"] = depth
        if root is not None:
            structure["routing"]["root"] = root
    return edit


@pytest.mark.parametrize("edit, message", [
    (_routing_sizes(depth=10**9), "routing depth is 1000000000"),
    (_routing_sizes(depth=1), "routing depth is 1"),
    (_routing_sizes(root=2), "routing root must be node 0"),
    (lambda s: s.update(partition=[7]), "partition: must be distinct column indices"),
    (lambda s: s["variables"].append(dict(s["variables"][0])), "listed twice"),
])
def test_tampered_table_structure_is_refused(tmp_path, edit, message):
    path = tmp_path / "table.safetensors"
    _routed_model().table.save(path)
    _tamper(path, edit_structure=edit)
    with pytest.raises(ModelFileError, match=message):
        load(path)


def _node(kind):
    """A structure edit applied to the first node of type ``kind``."""
    def select(structure):
        return next((i, n) for i, n in enumerate(structure["nodes"]) if n["type"] == kind)
    return select


def _children(value):
    def edit(structure):
        position, node = _node("SumUnit")(structure)
        node["children"] = value(position)
    return edit


@pytest.mark.parametrize("edit, message", [
    (_children(lambda k: [k]), "must name earlier nodes"),  # itself: a cycle
    (_children(lambda k: [k + 1, k + 2]), "must name earlier nodes"),  # forward
    (_children(lambda k: [999]), "must name earlier nodes"),
    (_children(lambda k: [-1, 0]), "must name earlier nodes"),
    (_children(lambda k: [True, 0]), "must name earlier nodes"),
    (_children(lambda k: "0"), "must name earlier nodes"),
    (lambda s: _node("IntervalLeaf")(s)[1].update(variable="nope"), "unknown variable 'nope'"),
    (lambda s: _node("IntervalLeaf")(s)[1]["tensors"].update(edges="gone"), r"tensors \['gone'\] are not in"),
    (lambda s: _node("SumUnit")(s)[1].update(split={"variable": "x", "threshold": float("nan")}), "not finite"),
    (lambda s: s["nodes"][0].update(type="Mystery"), "unknown unit type 'Mystery'"),
    (lambda s: s.update(nodes=[]), "holds no units"),
])
def test_tampered_unit_structure_is_refused(tmp_path, edit, message):
    path = tmp_path / "units.safetensors"
    _routed_model().save(path)
    _tamper(path, edit_structure=edit)
    with pytest.raises(ModelFileError, match=message) as info:
        load(path)
    assert str(path) in str(info.value)


def _leaf_tensor(name, change):
    def edit(tensors):
        key = sorted(k for k in tensors if k.endswith(name))[0]
        tensors[key] = change(tensors[key])
    return edit


@pytest.mark.parametrize("edit, message", [
    (_leaf_tensor(".probs", lambda t: t * torch.cat([-torch.ones(1), torch.ones(t.numel() - 1)]).double()),
     "negative entries"),
    (_leaf_tensor(".weights", lambda t: torch.cat([t, t])), "must have 2 entries"),
    (_leaf_tensor(".edges", lambda t: t.reshape(1, -1)), "1-D tensor"),
    (_leaf_tensor(".probs", lambda t: t.half()), "float16; model files hold float32 or float64"),
])
def test_tampered_unit_tensors_are_refused(tmp_path, edit, message):
    path = tmp_path / "units.safetensors"
    _routed_model().save(path)
    _tamper(path, edit)
    with pytest.raises(ModelFileError, match=message):
        load(path)


def test_header_sizes_are_checked_against_the_file_before_reading(tmp_path):
    import json

    path = tmp_path / "model.safetensors"
    two_leaf_tree().save(path)
    data = path.read_bytes()
    size = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + size])
    name = next(k for k in header if k != "__metadata__")
    header[name]["shape"], header[name]["data_offsets"] = [10**9], [0, 8 * 10**9]  # 8 GB declared
    text = json.dumps(header).encode()
    path.write_bytes(len(text).to_bytes(8, "little") + text + data[8 + size :])
    with pytest.raises(ModelFileError, match=f"{name}.*does not fit"):
        load(path)
    path.write_bytes((10**12).to_bytes(8, "little") + data[8:])  # a header longer than the file
    with pytest.raises(ModelFileError, match="the header declares"):
        load(path)


@pytest.mark.parametrize("call, error", [
    (lambda t: t.log_likelihood(torch.zeros(2, 3), mask="x"), ShapeError),
    (lambda t: t.conditional_probability({X: (0, 1)}, torch.zeros(1, 3), "x"), ShapeError),
    (lambda t: Event.from_bounds(t.variables, "a", "b"), ShapeError),
    (lambda t: UniformLeaf(X, "a", 1), InvalidParameterError),
    (lambda t: DiracLeaf(X, "a"), InvalidParameterError),
    (lambda t: DiracLeaf(X, [0.1, 0.2]), InvalidParameterError),
    (lambda t: CategoricalLeaf(ARM, {"left": 1}), InvalidParameterError),
    (lambda t: t.marginal(None), EventError),
    (lambda t: SumUnit(5, [1.0]), StructureError),
    (lambda t: ProductUnit(None), StructureError),
])
def test_values_of_the_wrong_type_get_typed_errors(call, error):
    with pytest.raises(error):
        call(two_leaf_tree())
