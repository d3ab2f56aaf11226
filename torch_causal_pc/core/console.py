"""What the command lines print besides their results: warnings as one ``warning: ...`` line on stderr."""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator


def _one_line(message: Warning | str, category: type[Warning], filename: str, lineno: int,
              file: object = None, line: str | None = None) -> None:
    print(f"warning: {message}", file=sys.stderr)


@contextlib.contextmanager
def warnings_as_lines() -> Iterator[None]:
    """Within it, every warning shown is one ``warning: <message>`` line on stderr (a command's user needs
    the message, not the source line that raised it); the previous warning settings return on exit."""
    with warnings.catch_warnings():
        warnings.showwarning = _one_line
        yield
