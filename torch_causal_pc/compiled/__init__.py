"""The parts of a compiled table: leaf forms, cells, the routing tree, per-factor evaluation."""
