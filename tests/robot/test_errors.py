"""One error root: every exception class defined anywhere in ``robot`` derives from ``RobotError`` and is
importable from ``robot.errors``."""

import importlib
import inspect
import pkgutil

import robot
import robot.errors
from robot.errors import RobotError


def robot_modules():
    yield robot
    for info in pkgutil.walk_packages(robot.__path__, "robot."):
        yield importlib.import_module(info.name)


def test_every_robot_exception_derives_from_the_root_and_is_in_robot_errors():
    found = {}
    for module in robot_modules():
        for name, value in vars(module).items():
            if inspect.isclass(value) and issubclass(value, BaseException) and value.__module__.startswith("robot"):
                found[name] = value
    assert len(found) >= 8
    for name, error in found.items():
        assert issubclass(error, RobotError), f"{error.__module__}.{name} does not derive from RobotError"
        assert getattr(robot.errors, name) is error, f"{name} is not importable from robot.errors"


def test_errors_keep_their_builtin_bases():
    assert issubclass(robot.errors.WorldFileError, ValueError)
    assert issubclass(robot.errors.MalformedURDFError, ValueError)
    assert issubclass(robot.errors.ExperimentError, RuntimeError)
