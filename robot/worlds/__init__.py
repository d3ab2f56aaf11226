"""Worlds as data: every JSON file in this folder is a world (``loader.available_worlds``), a path to such a
file is one too; the remap that carries plans from one world to another follows from the two files."""
