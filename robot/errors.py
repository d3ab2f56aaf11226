"""Every exception of ``robot``, under one root: ``except RobotError`` catches them all.

Each keeps the builtin base its callers relied on before the root existed (``ValueError`` for bad input,
``RuntimeError`` for a run that cannot go on), and each message names the file, field, link, row or name at
fault.
"""

from __future__ import annotations

from pathlib import Path


class RobotError(Exception):
    """Base class of every error raised by ``robot``."""


class RobotModelError(RobotError, ValueError):
    """A robot description cannot be turned into a usable model, or a kinematics input is malformed."""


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


class CollisionGeometryError(RobotError, ValueError):
    """A collision shape cannot be turned into fcl geometry (names the link and the shape)."""


class WorldFileError(RobotError, ValueError):
    """A world file is missing, malformed, or holds an implausible value (names file and field)."""


class WorldGeometryError(WorldFileError):
    """A well-formed world file the robot cannot be put in: its start overlaps an obstacle (names the file,
    the field and the box), or an experiment's success threshold lies above its target (names the heights)."""


class WorldPlausibilityWarning(RobotError, UserWarning):
    """A valid world file with an implausible placement: the object or the target not resting on the surface
    under it (floating, or inside a box). Names the file, the field and the heights; the world still loads."""


class PlanError(RobotError, ValueError):
    """Plans cannot be built from the given data (wrong shape, missing column, non-numeric value)."""


class RegistryError(RobotError, ValueError):
    """A tester stage or an experiment method cannot be registered (its name is taken, its declaration is
    incomplete) or the name asked for is not registered."""


class StageError(RobotError, ValueError):
    """A tester stage returned a malformed result (names the stage and what is wrong)."""


class EpisodeStoreError(RobotError, ValueError):
    """A bad episode row, CSV file or store URL (the message names the row, column or file)."""


class StoreInUseError(EpisodeStoreError):
    """Another run holds the episode store's run lock."""


class ExperimentError(RobotError, RuntimeError):
    """The experiment cannot go on (failed certificate, inconsistent resume, ...); the message says why."""
