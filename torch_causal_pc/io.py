"""Saving and loading circuits: one safetensors file, structure as JSON metadata, no pickle, no code.

A unit DAG keeps its sharing (a unit used twice is stored once); a leaf table is stored as its tensors. Leaves
are stored by their registered kind (:mod:`torch_causal_pc.units.registry`) and their ``state()``, and read back
with that kind's ``from_state``.

Loading trusts nothing in the file. The header is read first and every tensor it declares is checked against
the file's size before any tensor is read (safetensors allocates what the header says). Unit files are rebuilt
through the ordinary constructors (which check every parameter), with children that must name earlier nodes
(so no cycle can be stored); table files go through :meth:`LeafTable.validate`. Anything wrong raises
:class:`ModelFileError` naming the file and the node or tensor at fault. Saving writes through
:func:`~torch_causal_pc.core.files.atomic_write`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from .circuit import Circuit
from .compiled.cells import CellTable
from .compiled.routing import RoutingTree
from .core.files import atomic_write
from .core.variables import Continuous, Symbolic, Variable
from .errors import CircuitError, ModelFileError
from .lowering.nodes import children_first
from .table import LeafTable
from .units import Leaf, ProductUnit, Split, SumUnit, Unit, leaf_kind

FORMAT = "torch-causal-pc"
VERSION = 1
_TABLE_TENSORS = ("log_weights", "bounds", "probs", "point", "point_value")
MAX_HEADER_BYTES = 1 << 26  # 64 MiB of JSON header (safetensors itself stops at 100 MB)
_ITEM_BYTES = {"BOOL": 1, "U8": 1, "I8": 1, "I16": 2, "U16": 2, "F16": 2, "BF16": 2, "I32": 4, "U32": 4, "F32": 4,
               "I64": 8, "U64": 8, "F64": 8}
_FLOATS = (torch.float32, torch.float64)


def save(circuit: Circuit, path: str | Path) -> None:
    """Writes ``circuit`` (a unit or a leaf table) to ``path``, atomically (a temporary file in the same
    directory, renamed onto ``path``; see :func:`~torch_causal_pc.core.files.atomic_write`).

    Raises:
        ModelFileError: ``circuit`` is neither, or the file cannot be written (names it), including a
            ``path`` that is a directory, device node, FIFO or socket.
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
    contents = {k: v.detach().contiguous().clone() for k, v in tensors.items()}
    try:
        atomic_write(path, lambda temporary: save_file(contents, str(temporary), metadata=metadata))
    except (OSError, SafetensorError, CircuitError) as err:
        raise ModelFileError(f"cannot write {path}: {err}") from err


def load(path: str | Path) -> Circuit:
    """Reads a circuit written by :func:`save`, checking everything (see the module docstring).

    Raises:
        ModelFileError: a missing, corrupt, foreign or tampered file, or an unknown leaf kind (names the file,
            and the node or tensor at fault).
    """
    path = Path(path)
    try:
        metadata = _checked_header(path).get("__metadata__") or {}
        tensors = load_file(str(path))
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from exc
    except (OSError, SafetensorError, ValueError, TypeError, RecursionError) as exc:
        raise ModelFileError(f"{path}: not a readable safetensors file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a {FORMAT} model file")
    if metadata.get("version") != str(VERSION):
        raise ModelFileError(f"{path}: format version {metadata.get('version')!r}, this library reads {VERSION}")
    try:
        for name, tensor in tensors.items():
            if tensor.is_floating_point() and tensor.dtype not in _FLOATS:
                raise ModelFileError(f"tensor {name!r} is {tensor.dtype}; model files hold float32 or float64")
        structure = json.loads(metadata["structure"])
        if not isinstance(structure, dict):
            raise ModelFileError("the structure is not a JSON object")
        variables = _variables(structure["variables"])
        if structure["kind"] == "units":
            return _units_from_records(structure["nodes"], variables, tensors)
        if structure["kind"] == "table":
            return _table_from_tensors(structure, variables, tensors)
        raise ModelFileError(f"unknown circuit kind {structure['kind']!r}")
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from exc
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, CircuitError) as exc:
        raise ModelFileError(f"{path}: corrupt model structure ({type(exc).__name__}: {exc})") from exc


def _checked_header(path: Path) -> dict[str, Any]:
    """The safetensors header of ``path``, after checking that every tensor it declares lies inside the
    file: nothing is allocated for sizes the file does not hold."""
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(8)
        if len(head) < 8:
            raise ModelFileError(f"{size} bytes, shorter than a safetensors header")
        length = int.from_bytes(head, "little")
        if length > min(size - 8, MAX_HEADER_BYTES):
            raise ModelFileError(f"the header declares {length} bytes; the file holds {size - 8} after its size "
                                 f"field (at most {MAX_HEADER_BYTES} are read)")
        header = json.loads(handle.read(length))
    if not isinstance(header, dict):
        raise ModelFileError("the header is not a JSON object")
    data = size - 8 - length
    for name, entry in header.items():
        if name == "__metadata__":
            if not isinstance(entry, dict) or not all(isinstance(v, str) for v in entry.values()):
                raise ModelFileError("the header's __metadata__ is not a map of strings")
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("dtype"), str) or entry["dtype"] not in _ITEM_BYTES:
            raise ModelFileError(f"tensor {name!r}: no known dtype in {entry!r}")
        shape, offsets = entry.get("shape"), entry.get("data_offsets")
        if not isinstance(shape, list) or len(shape) > 8 or not all(_count(n) for n in shape):
            raise ModelFileError(f"tensor {name!r}: shape {shape!r} is not a list of at most 8 sizes")
        if not isinstance(offsets, list) or len(offsets) != 2 or not all(_count(n) for n in offsets):
            raise ModelFileError(f"tensor {name!r}: data_offsets {offsets!r} are not two byte positions")
        begin, end = offsets
        if not begin <= end <= data or end - begin != math.prod(shape) * _ITEM_BYTES[entry["dtype"]]:
            raise ModelFileError(f"tensor {name!r}: shape {shape} of {entry['dtype']} does not fit bytes "
                                 f"{begin}..{end} of the {data} data bytes")
    return header


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _variable_record(var: Variable) -> dict[str, Any]:
    if isinstance(var, Symbolic):
        return {"name": var.name, "kind": "symbolic", "values": list(var.values)}
    return {"name": var.name, "kind": "continuous"}


def _variables(records: Any) -> dict[str, Variable]:
    """The file's variables by name, in file order."""
    if not isinstance(records, list) or not records:
        raise ModelFileError("the structure lists no variables")
    variables: dict[str, Variable] = {}
    for i, record in enumerate(records):
        if not isinstance(record, dict) or not isinstance(record.get("name"), str):
            raise ModelFileError(f"variable record {i} is not {{'name': ..., 'kind': ...}}: {record!r}")
        if record["name"] in variables:
            raise ModelFileError(f"variable {record['name']!r} is listed twice")
        variables[record["name"]] = _variable_from_record(record)
    return variables


def _variable_from_record(record: dict[str, Any]) -> Variable:
    if record.get("kind") == "symbolic":
        values = record.get("values")
        if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
            raise ModelFileError(f"symbolic variable {record['name']!r}: values {values!r} are not a list of names")
        return Symbolic(record["name"], tuple(values))
    if record.get("kind") == "continuous":
        return Continuous(record["name"])
    raise ModelFileError(f"variable {record['name']!r}: unknown kind {record.get('kind')!r}")


def _unit_records(root: Unit, tensors: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
    """Nodes in children-first order; each names its children by position in the list."""
    records: list[dict[str, Any]] = []
    position: dict[int, int] = {}
    for unit in children_first(root):  # iterative: DAGs may be deep
        if isinstance(unit, Leaf):
            record: dict[str, Any] = {"type": unit.kind, "variable": unit.variable.name}
            buffers = unit.state()
        else:
            record = {"type": type(unit).__name__, "children": [position[id(c)] for c in unit.children_units]}
            if isinstance(unit, SumUnit) and hasattr(unit, "split"):  # a JPT's split tag (None: never split)
                record["split"] = unit.split.to_record() if unit.split is not None else None
            buffers = dict(unit.named_buffers(recurse=False))
        for name, buffer in buffers.items():
            key = f"n{len(records)}.{name}"
            tensors[key] = buffer
            record.setdefault("tensors", {})[name] = key
        position[id(unit)] = len(records)
        records.append(record)
    return records


def _units_from_records(records: Any, variables: dict[str, Variable], tensors: dict[str, torch.Tensor]) -> Unit:
    if not isinstance(records, list) or not records:
        raise ModelFileError("the file holds no units")
    built: list[Unit] = []
    for position, record in enumerate(records):
        if not isinstance(record, dict):
            raise ModelFileError(f"node {position} is not a record: {record!r}")
        kind = record.get("type")
        where = f"node {position} ({kind})"
        names = record.get("tensors", {})
        if not isinstance(names, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in names.items()):
            raise ModelFileError(f"{where}: its tensors {names!r} are not a map of names")
        missing = [key for key in names.values() if key not in tensors]
        if missing:
            raise ModelFileError(f"{where}: tensors {missing} are not in the file")
        stored = {name: tensors[key] for name, key in names.items()}
        try:
            built.append(_unit(record, kind, stored, built, variables, position))
        except ModelFileError as exc:
            raise ModelFileError(f"{where}: {exc}") from exc
        except (CircuitError, TypeError, ValueError) as exc:
            raise ModelFileError(f"{where}, tensors {sorted(names.values())}: {type(exc).__name__}: {exc}") from exc
    return built[-1]


def _unit(record: dict[str, Any], kind: Any, stored: dict[str, torch.Tensor], built: list[Unit],
          variables: dict[str, Variable], position: int) -> Unit:
    if kind in ("SumUnit", "ProductUnit"):
        children = record.get("children")
        if not isinstance(children, list) or not all(_count(i) and i < position for i in children):
            raise ModelFileError(f"children {children!r} must name earlier nodes (0..{position - 1})")
        if kind == "ProductUnit":
            return ProductUnit([built[i] for i in children])
        unit = SumUnit([built[i] for i in children], stored.get("weights"))
        if "split" in record:
            unit.split = _split(record["split"], variables, unit)
        return unit
    if not isinstance(kind, str):
        raise ModelFileError(f"unknown unit type {kind!r}")
    try:
        cls = leaf_kind(kind)
    except KeyError:
        raise ModelFileError(f"unknown unit type {kind!r}") from None
    if record.get("variable") not in variables:
        raise ModelFileError(f"unknown variable {record.get('variable')!r}")
    return cls.from_state(variables[record["variable"]], stored)


def _split(record: Any, variables: dict[str, Variable], unit: SumUnit) -> Split | None:
    """A JPT split tag, checked against the unit it tags."""
    if record is None:
        return None
    if not isinstance(record, dict) or record.get("variable") not in {v.name for v in unit.scope}:
        raise ModelFileError(f"split {record!r} does not name a variable of the unit")
    split = Split.from_record(record, variables)
    if split.threshold is not None and not math.isfinite(split.threshold):
        raise ModelFileError(f"split threshold {split.threshold} is not finite")
    if split.threshold is None and not (isinstance(split.variable, Symbolic) and isinstance(record["left_values"], list)
                                        and split.left_values <= set(split.variable.values)):
        raise ModelFileError(f"split {record!r} does not give values of {split.variable.name!r}")
    return split


def _table_from_tensors(structure: dict[str, Any], variables: dict[str, Variable],
                        tensors: dict[str, torch.Tensor]) -> LeafTable:
    ordered = tuple(variables.values())
    for name in (*_TABLE_TENSORS, "edges", "cdf"):
        if name not in tensors:
            raise ModelFileError(f"table tensor {name!r} is missing")
    if tensors["point"].dtype != torch.bool:
        raise ModelFileError(f"table tensor 'point' must be bool, got {tensors['point'].dtype}")
    partition = structure.get("partition", [])
    if not isinstance(partition, list):
        raise ModelFileError(f"the partition {partition!r} is not a list of columns")
    routing = None
    if "routing" in structure:
        sizes = structure["routing"]
        if not isinstance(sizes, dict):
            raise ModelFileError(f"routing sizes {sizes!r} are not a record")
        arrays = {}
        for name in RoutingTree.ARRAYS:
            if f"routing.{name}" not in tensors:
                raise ModelFileError(f"table tensor 'routing.{name}' is missing")
            arrays[name] = tensors[f"routing.{name}"]
        num_components = tensors["log_weights"].numel()
        routing = RoutingTree.from_state(arrays, sizes, num_components, [v.is_symbolic for v in ordered])
    table = LeafTable(
        ordered, tensors["log_weights"], CellTable(tensors["edges"], tensors["cdf"]), tensors["bounds"],
        tensors["probs"], tensors["point"], tensors["point_value"], tuple(partition), routing=routing,
    )
    table.validate()
    return table
