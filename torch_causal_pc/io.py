"""Saving and loading circuits: one safetensors file, structure as JSON metadata, no pickle, no code.

A unit DAG keeps its sharing (a unit used twice is stored once); a leaf table is stored as its tensors. Leaves
are stored by their registered kind (:mod:`torch_causal_pc.units.registry`) and their ``state()``, and read back
with that kind's ``from_state``. Loading rebuilds everything through the ordinary constructors, so a tampered
file fails their checks.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .circuit import Circuit
from .compiled.cells import CellTable
from .compiled.routing import RoutingTree
from .core.variables import Continuous, Symbolic, Variable
from .errors import CircuitError, ModelFileError
from .table import LeafTable
from .units import Leaf, ProductUnit, Split, SumUnit, Unit, leaf_kind

FORMAT = "torch-causal-pc"
VERSION = 1
_TABLE_TENSORS = ("log_weights", "bounds", "probs", "point", "point_value")


def save(circuit: Circuit, path: str | Path) -> None:
    """Writes ``circuit`` (a unit or a leaf table) to ``path``.

    Raises:
        ModelFileError: ``circuit`` is neither, or the file cannot be written (names it).
    """
    tensors: dict[str, torch.Tensor] = {}
    variables = [_variable_record(v) for v in circuit.variables]
    if isinstance(circuit, Unit):
        structure: dict[str, Any] = {"kind": "units", "variables": variables, "nodes": _unit_records(circuit, tensors)}
    elif isinstance(circuit, LeafTable):
        for name in _TABLE_TENSORS:
            tensors[name] = getattr(circuit, name)
        tensors["edges"], tensors["cdf"] = circuit.cells.edges, circuit.cells.cdf
        structure = {"kind": "table", "variables": variables, "partition": list(circuit.partition)}
        if circuit.routing is not None:
            arrays, structure["routing"] = circuit.routing.state()
            tensors.update({f"routing.{name}": array for name, array in arrays.items()})
    else:
        raise ModelFileError(f"cannot save a {type(circuit).__name__}")
    metadata = {"format": FORMAT, "version": str(VERSION), "structure": json.dumps(structure)}
    try:
        save_file({k: v.detach().contiguous().clone() for k, v in tensors.items()}, str(path), metadata=metadata)
    except (OSError, SafetensorError) as err:
        raise ModelFileError(f"cannot write {path}: {err}") from err


def load(path: str | Path) -> Circuit:
    """Reads a circuit written by :func:`save`, rebuilding every unit through its constructor's checks.

    Raises:
        ModelFileError: a missing, corrupt, foreign or tampered file, or an unknown leaf kind (names the file).
    """
    path = Path(path)
    try:
        tensors = load_file(str(path))
        with open(path, "rb") as handle:
            header_size = int.from_bytes(handle.read(8), "little")
            header = json.loads(handle.read(header_size))
    except (OSError, SafetensorError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a readable safetensors file ({exc})") from exc
    metadata = header.get("__metadata__") or {}
    if metadata.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a {FORMAT} model file")
    if metadata.get("version") != str(VERSION):
        raise ModelFileError(f"{path}: format version {metadata.get('version')!r}, this library reads {VERSION}")
    try:
        structure = json.loads(metadata["structure"])
        variables = {r["name"]: _variable_from_record(r) for r in structure["variables"]}
        if structure["kind"] == "units":
            return _units_from_records(structure["nodes"], variables, tensors)
        if structure["kind"] == "table":
            return _table_from_tensors(structure, variables, tensors)
        raise ModelFileError(f"{path}: unknown circuit kind {structure['kind']!r}")
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, CircuitError) as exc:
        raise ModelFileError(f"{path}: corrupt model structure ({type(exc).__name__}: {exc})") from exc


def _variable_record(var: Variable) -> dict[str, Any]:
    if isinstance(var, Symbolic):
        return {"name": var.name, "kind": "symbolic", "values": list(var.values)}
    return {"name": var.name, "kind": "continuous"}


def _variable_from_record(record: dict[str, Any]) -> Variable:
    if record["kind"] == "symbolic":
        return Symbolic(record["name"], tuple(record["values"]))
    if record["kind"] == "continuous":
        return Continuous(record["name"])
    raise ValueError(f"unknown variable kind {record['kind']!r}")


def _unit_records(root: Unit, tensors: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Nodes in children-first order; each names its children by position in the list."""
    records: list[dict[str, Any]] = []
    position: dict[int, int] = {}

    def visit(unit: Unit) -> int:
        if id(unit) in position:
            return position[id(unit)]
        if isinstance(unit, Leaf):
            record: dict[str, Any] = {"type": unit.kind, "variable": unit.variable.name}
            buffers = unit.state()
        else:
            record = {"type": type(unit).__name__, "children": [visit(c) for c in unit.children_units]}
            if isinstance(unit, SumUnit) and hasattr(unit, "split"):  # a JPT's split tag (None: never split)
                record["split"] = unit.split.to_record() if unit.split is not None else None
            buffers = dict(unit.named_buffers(recurse=False))
        for name, buffer in buffers.items():
            key = f"n{len(records)}.{name}"
            tensors[key] = buffer
            record.setdefault("tensors", {})[name] = key
        position[id(unit)] = len(records)
        records.append(record)
        return position[id(unit)]

    visit(root)
    return records


def _units_from_records(records: list[dict[str, Any]], variables: dict[str, Variable],
                        tensors: dict[str, torch.Tensor]) -> Unit:
    built: list[Unit] = []
    for record in records:
        stored = {name: tensors[key] for name, key in record.get("tensors", {}).items()}
        kind = record["type"]
        if kind == "SumUnit":
            unit: Unit = SumUnit([built[i] for i in record["children"]], stored["weights"])
            if "split" in record:
                unit.split = Split.from_record(record["split"], variables) if record["split"] else None
        elif kind == "ProductUnit":
            unit = ProductUnit([built[i] for i in record["children"]])
        else:
            try:
                cls = leaf_kind(kind)
            except KeyError:
                raise ModelFileError(f"unknown unit type {kind!r}") from None
            unit = cls.from_state(variables[record["variable"]], stored)
        built.append(unit)
    if not built:
        raise ModelFileError("the file holds no units")
    return built[-1]


def _table_from_tensors(structure: dict[str, Any], variables: dict[str, Variable],
                        tensors: dict[str, torch.Tensor]) -> LeafTable:
    ordered = tuple(variables[r["name"]] for r in structure["variables"])
    n_cont = sum(not v.is_symbolic for v in ordered)
    n_comp = tensors["log_weights"].numel()
    if tensors["edges"].shape[:2] != (n_cont, n_comp) or tensors["bounds"].shape != (n_cont, n_comp, 2):
        raise ModelFileError("table tensors do not match its variables and components")
    routing = None
    if "routing" in structure:
        arrays = {name: tensors[f"routing.{name}"] for name in RoutingTree.ARRAYS}
        routing = RoutingTree.from_state(arrays, structure["routing"], n_comp)
    return LeafTable(
        ordered, tensors["log_weights"], CellTable(tensors["edges"], tensors["cdf"]), tensors["bounds"],
        tensors["probs"], tensors["point"].bool(), tensors["point_value"], tuple(structure["partition"]),
        routing=routing,
    )
