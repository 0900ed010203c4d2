"""MJX, imported without its notice about the optional Warp backend.

``mujoco.mjx`` tries the Warp backend when it is imported and, where the ``warp`` package is not
installed (this project uses MJX's JAX backend, which needs no Warp), prints "Failed to import
warp: No module named 'warp'" and the same for mujoco_warp, on standard output, for every program
that imports it: noise in the demo's output and in anything a user pipes from a script. This
module imports MJX once with standard output captured and passes on every line except those two
notices (a Warp that is installed but fails to load is still reported). ``sim`` imports it first,
so that ``from mujoco import mjx`` anywhere later finds the module already loaded."""

from __future__ import annotations

import contextlib
import io
import sys

_captured = io.StringIO()
with contextlib.redirect_stdout(_captured):
    from mujoco import mjx as mjx  # noqa: E402


def _is_warp_absent_notice(line: str) -> bool:
    return line.startswith("Failed to import") and "No module named 'warp'" in line


for _line in _captured.getvalue().splitlines():
    if not _is_warp_absent_notice(_line):
        print(_line, file=sys.stdout)
del _captured
