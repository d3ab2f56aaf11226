"""Typed errors of the robot model loader."""

from __future__ import annotations

from pathlib import Path


class RobotModelError(ValueError):
    """A robot description cannot be turned into a usable model."""


class MalformedURDFError(RobotModelError):
    """The URDF is not valid XML or an element of it is missing or malformed."""

    def __init__(self, urdf: Path | str, element: str, problem: str):
        self.urdf, self.element, self.problem = str(urdf), element, problem
        super().__init__(f"{urdf}: {element}: {problem}")


class MissingMeshError(RobotModelError):
    """A collision mesh named in the URDF does not exist on disk."""

    def __init__(self, urdf: Path | str, link: str, filename: str, resolved: Path | None):
        self.urdf, self.link, self.filename, self.resolved = str(urdf), link, filename, resolved
        where = f" (looked for {resolved})" if resolved is not None else ""
        super().__init__(f"{urdf}: link '{link}': collision mesh '{filename}' not found{where}")
