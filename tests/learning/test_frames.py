"""Training-data handling: inference of variables, encoding, and the bad-input errors."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from torch_causal_pc import Continuous, InvalidDataError, ShapeError, Symbolic, VariableError, fit_jpt
from torch_causal_pc.learning.frames import MAX_MAGNITUDE, training_matrix


def test_dataframe_columns_become_variables_with_codes():
    frame = pd.DataFrame(
        {
            "x": [0.5, 1.5, 2.5],
            "arm": pd.Series(["right", "left", "right"], dtype="string"),
            "obj": np.array(["b", "a", "b"], dtype=object),
            "cat": pd.Categorical(["z", "y", "z"], categories=["z", "y"]),
            "flag": [True, False, True],
            "count": [1, 2, 3],
        }
    )
    variables, x = training_matrix(frame)
    assert variables == (
        Continuous("x"),
        Symbolic("arm", ["left", "right"]),
        Symbolic("obj", ["a", "b"]),
        Symbolic("cat", ["z", "y"]),
        Symbolic("flag", ["False", "True"]),
        Continuous("count"),
    )
    expected = [[0.5, 1, 1, 0, 1, 1], [1.5, 0, 0, 1, 0, 2], [2.5, 1, 1, 0, 1, 3]]
    assert torch.equal(x, torch.tensor(expected, dtype=torch.float64))


def test_given_variables_select_and_order_dataframe_columns():
    frame = pd.DataFrame({"a": [1.0, 2.0], "arm": ["L", "R"], "unused": [0, 0]})
    arm = Symbolic("arm", ["R", "L"])
    variables, x = training_matrix(frame, [arm, Continuous("a")])
    assert variables == (arm, Continuous("a"))
    assert x.tolist() == [[1.0, 1.0], [0.0, 2.0]]


def test_arrays_and_tensors_get_default_names():
    variables, x = training_matrix(np.arange(6.0).reshape(3, 2))
    assert [v.name for v in variables] == ["x0", "x1"]
    _, y = training_matrix(torch.arange(6.0).reshape(3, 2))
    assert torch.equal(x, y) and y.dtype == torch.float64


def test_string_array_is_encoded_through_a_frame():
    variables, x = training_matrix(
        np.array([["a", "1.5"], ["b", "2.5"]], dtype=object), [Symbolic("s", ["a", "b"]), Continuous("v")]
    )
    assert x.tolist() == [[0.0, 1.5], [1.0, 2.5]]


def test_nan_rows_name_the_columns_and_count():
    frame = pd.DataFrame(
        {"a": [1.0, np.nan, 3.0, np.nan], "b": ["x", "y", None, "x"], "c": [1.0, 2.0, 3.0, 4.0]}
    )
    with pytest.raises(InvalidDataError, match=r"3 of 4 rows hold NaN \(in columns \['a', 'b'\]\), first in row 1, "
                                               r"variable 'a'"):
        training_matrix(frame)
    variables, x = training_matrix(frame, dropna=True)
    assert x.tolist() == [[1.0, 0.0, 1.0]]


def test_all_nan_with_dropna_is_empty():
    with pytest.raises(InvalidDataError, match="every row"):
        training_matrix(torch.full((3, 2), float("nan")), dropna=True)


def test_infinite_values_name_row_and_variable():
    x = torch.zeros(4, 2)
    x[2, 1] = float("inf")
    with pytest.raises(InvalidDataError, match=r"row 2, variable 'x1'"):
        training_matrix(x)


@pytest.mark.parametrize("data", [torch.zeros(0, 3), np.zeros((5, 0)), pd.DataFrame({"a": []}),
                                  pd.DataFrame({"a": ["x", "y"], "b": [1.0, 2.0]}).iloc[:0]])
def test_empty_data(data):
    with pytest.raises(InvalidDataError, match="empty data"):
        training_matrix(data)


@pytest.mark.parametrize("column", [pd.date_range("2026-01-01", periods=3, freq="h"),
                                    pd.to_timedelta([1, 2, 3], unit="s")])
def test_time_columns_are_refused_with_a_way_out(column):
    with pytest.raises(VariableError, match="column 't' holds .*convert it"):
        training_matrix(pd.DataFrame({"t": column, "v": [1.0, 2.0, 3.0]}))


def test_shape_errors():
    with pytest.raises(ShapeError, match="2-D"):
        training_matrix(torch.zeros(5))
    with pytest.raises(ShapeError, match="3 columns but 2 variables"):
        training_matrix(torch.zeros(4, 3), [Continuous("a"), Continuous("b")])
    with pytest.raises(ShapeError, match="DataFrame"):
        training_matrix([[1.0, 2.0]])


def test_unknown_symbolic_value_and_bad_code():
    frame = pd.DataFrame({"arm": ["L", "R", "X"]})
    with pytest.raises(VariableError, match=r"row 2: 'X' is not a value of 'arm'"):
        training_matrix(frame, [Symbolic("arm", ["L", "R"])])
    with pytest.raises(VariableError, match=r"row 1: 2.0 is not a code of 'arm'"):
        training_matrix(torch.tensor([[0.0], [2.0]]), [Symbolic("arm", ["L", "R"])])


def test_missing_column_and_non_numeric_continuous():
    frame = pd.DataFrame({"a": ["p", "q"]})
    with pytest.raises(VariableError, match=r"\['b'\] are not columns"):
        training_matrix(frame, [Continuous("b")])
    with pytest.raises(VariableError, match="'a' is not numeric"):
        training_matrix(frame, [Continuous("a")])


@pytest.mark.parametrize("value", [1.5e154, 1e308, -1e308, 1.1e100])
def test_magnitudes_the_fit_cannot_carry_are_refused_naming_row_and_column(value):
    frame = pd.DataFrame({"a": np.linspace(0, 1, 50), "arm": ["L", "R"] * 25})
    frame.loc[17, "a"] = value
    with pytest.raises(InvalidDataError, match=r"beyond \+-1e\+100, first in row 17, variable 'a'.*<= 1e\+100"):
        training_matrix(frame)
    with pytest.raises(InvalidDataError, match="first in row 17, variable 'x0'"):
        training_matrix(torch.tensor(frame[["a"]].to_numpy()))


def test_rows_in_messages_count_the_input_rows_after_dropna():
    x = torch.tensor([[math.nan, 0.0], [0.0, 0.0], [1e300, 0.0]], dtype=torch.float64)
    with pytest.raises(InvalidDataError, match="first in row 2, variable 'x0'"):
        training_matrix(x, dropna=True)
    x[2, 0] = math.inf
    with pytest.raises(InvalidDataError, match="first in row 2, variable 'x0'"):
        training_matrix(x, dropna=True)


def test_the_magnitude_limit_is_what_the_fit_handles():
    rng = np.random.default_rng(0)
    frame = pd.DataFrame({"a": rng.uniform(0, 1, 400), "arm": rng.choice(["L", "R"], 400)})
    frame["z"] = np.where((frame.a > 0.5) & (frame.arm == "L"), 1.0, 0.0) + rng.normal(0, 0.01, 400)
    clean = fit_jpt(frame, min_samples_leaf=25)
    frame.loc[3, "z"] = MAX_MAGNITUDE  # one extreme value at the limit: still a working tree
    extreme = fit_jpt(frame, min_samples_leaf=25)
    event = {"a": (0.5, 1.0), "arm": {"L"}, "z": (0.7, 2.0)}
    assert extreme.table.num_components > 1
    assert float(extreme.probability(event)) == pytest.approx(float(clean.probability(event)), abs=0.02)
    assert torch.isfinite(extreme.table.cells.edges).all()


@pytest.mark.parametrize("dtype", [object, "str"])
def test_a_stray_string_in_a_numeric_column_names_the_row(dtype):
    frame = pd.DataFrame({"a": np.linspace(0, 1, 2000), "b": ["L", "R"] * 1000})
    frame["a"] = frame["a"].astype(dtype)
    frame.loc[1234, "a"] = "abc"
    with pytest.raises(InvalidDataError, match=r"column 'a' holds numbers, but row 1234 holds 'abc'"):
        training_matrix(frame)
    with pytest.raises(InvalidDataError, match="row 1234 holds 'abc'"):
        fit_jpt(frame)


def test_numbers_in_an_object_array_are_continuous():
    rng = np.random.default_rng(0)
    data = np.empty((200, 2), dtype=object)
    data[:, 0], data[:, 1] = rng.uniform(0, 1, 200), rng.choice(["left", "right"], 200)
    variables, x = training_matrix(data)
    assert variables == (Continuous("x0"), Symbolic("x1", ["left", "right"]))
    assert torch.equal(x[:, 0], torch.tensor(data[:, 0].astype(float)))
    frame = pd.DataFrame({"a": pd.Series([0.5, None, 2], dtype=object)})
    assert training_matrix(frame, dropna=True)[0] == (Continuous("a"),)


def test_columns_of_names_stay_symbolic():
    frame = pd.DataFrame({"arm": ["L", "R", "1", "L"], "codes": ["1", "2", "2", "1"], "a": [0.0, 1.0, 2.0, 3.0]})
    variables, _ = training_matrix(frame)  # mostly names (arm), or all numbers as strings (codes): symbolic
    assert variables[0] == Symbolic("arm", ["1", "L", "R"]) and variables[1] == Symbolic("codes", ["1", "2"])


def test_a_continuous_variable_names_the_row_that_is_not_a_number():
    frame = pd.DataFrame({"a": [0.5, "oops", 1.5]})
    with pytest.raises(VariableError, match=r"'a' is not numeric \(row 1 holds 'oops'\)"):
        training_matrix(frame, [Continuous("a")])
