"""Command line: ``gaussgrasp demo`` (also ``python -m gaussgrasp demo``)."""

from __future__ import annotations

from pathlib import Path

import tyro


def demo(out: Path = Path("gaussgrasp_out"), seed: int = 0) -> None:
    """Plan a grasp for each of 15 kitchen objects on one cluttered table and save a picture.

    Args:
        out: folder for the outputs (created if missing).
        seed: seed of the objects' placement on the table.
    """
    from .demo import run_demo

    run_demo(out, seed)


def entrypoint() -> None:
    tyro.extras.subcommand_cli_from_dict({"demo": demo}, prog="gaussgrasp")


if __name__ == "__main__":
    entrypoint()
