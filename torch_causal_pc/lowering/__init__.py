"""Lowering of unit DAGs: the node protocol, compilation into a leaf table, and layered evaluation."""
