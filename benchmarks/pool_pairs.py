"""Pool the paired comparisons of several Table I runs (``table1.py --compare ...`` JSONs):
every file's runs are matched by label, their per-trial series joined file after file, and
``table1.py``'s paired table (lifted, clean, the pushes: two-sided sign tests) printed over all
trials at once, e.g. for a test registered before the runs over seeds that were run apart.

    python benchmarks/pool_pairs.py benchmarks/results/table1_cpu_seed8.json \\
        benchmarks/results/table1_cpu_seed9.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.table1 import _paired_table  # noqa: E402


def pool_runs(docs: list[dict]) -> dict[str, dict]:
    """``{label: {"per_trial": {key: series}}}``: each label's per-trial series of every doc
    joined in order (strings of 0/1 joined, lists concatenated). Only the labels that every doc
    has, in the first doc's order, and only the series that all of them record; a doc whose runs
    do not share their worlds cannot be told apart here: pool only ``--compare`` JSONs."""
    if not docs:
        raise ValueError("no Table I JSON to pool")
    runs = [d.get("runs") for d in docs]
    if any(not isinstance(r, dict) or not r for r in runs):
        raise ValueError("every JSON must hold table1.py's 'runs'")
    labels = [k for k in runs[0] if all(k in r for r in runs[1:])]
    out: dict[str, dict] = {}
    for label in labels:
        series = [r[label].get("per_trial", {}) for r in runs]
        keys = [k for k in series[0] if all(k in s for s in series[1:])]
        per: dict[str, object] = {}
        for k in keys:
            parts = [s[k] for s in series]
            if all(isinstance(p, str) for p in parts):
                per[k] = "".join(parts)
            elif all(isinstance(p, list) for p in parts):
                per[k] = [v for p in parts for v in p]
            else:
                raise ValueError(f"run {label!r}: per-trial {k!r} is of different kinds")
        out[label] = {"per_trial": per}
    return out


def main(paths: tuple[Path, ...], /) -> None:
    """Print the paired table over the pooled trials of ``paths`` (table1.py JSONs)."""
    docs = []
    for p in paths:
        try:
            docs.append(json.loads(Path(p).read_text()))
        except (OSError, ValueError) as e:
            raise SystemExit(f"cannot read Table I JSON {p}: {e}") from e
    try:
        runs = pool_runs(docs)
    except ValueError as e:
        raise SystemExit(str(e)) from e
    n = {label: len(r["per_trial"].get("success", "")) for label, r in runs.items()}
    print(f"pooled {len(docs)} files: " + ", ".join(f"{k} {v} trials" for k, v in n.items()))
    text = _paired_table(runs)
    print(text or "no paired per-trial series in common (one run, or older JSONs)")


if __name__ == "__main__":
    tyro.cli(main)
