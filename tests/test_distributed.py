"""Table I over two processes (``jax.distributed`` on localhost, CPU collectives through gloo;
issue 39): each process runs its share of the batches, and process 0 writes the JSON, whose
trials are those of the same run in one process, trial by trial. One object in two batches (one
per process): one model, so each process compiles one program."""

import json
import socket
import subprocess
import sys
from pathlib import Path

from .cache import subprocess_env

ROOT = Path(__file__).resolve().parents[1]
ARGS = [
    "--trials", "4", "--seed", "3", "--batch-size", "2", "--objects", "Soda can",
    "--world.perception", "exact", "--world.clutter", "fixed", "--rounds", "1",
    "--episode.max-attempts", "1", "--episode.attempt-time", "3.0", "--episode.hold-time", "0.5",
    "--device", "cpu",
]  # fmt: skip


def _run(args, **kw):
    return subprocess.Popen(
        [sys.executable, "benchmarks/table1.py", *ARGS, *args],
        cwd=ROOT,
        env=subprocess_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def _trials(path: Path) -> dict:
    run = next(iter(json.loads(path.read_text())["runs"].values()))
    return run["per_trial"]


def test_two_processes_give_the_one_process_run(tmp_path: Path):
    one = _run(["--json", str(tmp_path / "one.json")])
    out, _ = one.communicate(timeout=900)
    assert one.returncode == 0, out[-3000:]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    both = [
        _run(
            [
                "--json",
                str(tmp_path / f"two{k}.json"),
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(k),
            ]  # fmt: skip
        )
        for k in (0, 1)
    ]
    outs = [p.communicate(timeout=900)[0] for p in both]
    for p, o in zip(both, outs, strict=True):
        assert p.returncode == 0, o[-3000:]
    assert (tmp_path / "two0.json").exists() and not (tmp_path / "two1.json").exists()
    want, got = _trials(tmp_path / "one.json"), _trials(tmp_path / "two0.json")
    assert set(want) == set(got)
    for k in want:
        assert got[k] == want[k], k
