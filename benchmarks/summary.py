"""Table I over several runs: one row per ``table1.py`` JSON (its seed, hardware, date) and run
label (``tof`` = the closed loop, ``blind``, ...), the totals over the files, and the issue's
targets checked on the closed loop's totals (>= 95% lifted, >= 88% at the first attempt, the
Nivea shower gel above 75%). The README's table of the CPU seeds is this script's output:

    python benchmarks/summary.py benchmarks/results/table1_cpu.json \\
        benchmarks/results/table1_cpu_seed2.json benchmarks/results/table1_cpu_seed3_8.json

A file without a label's run (e.g. no blind grasp) counts in that label's totals not at all:
each label's totals name how many files they pool.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGETS = {"overall": 0.95, "first_attempt": 0.88, "nivea": 0.75}
"""The issue's targets: lifted and lifted at the first attempt (at least), the Nivea shower gel's
success rate (above)."""

NIVEA = "Nivea shower gel"


def _frac(a: int, n: int) -> str:
    return f"{a}/{n} ({100.0 * a / n:.1f}%)" if n else "0/0"


def _object(run: dict, name: str) -> dict | None:
    return next((o for o in run.get("objects", []) if o.get("name") == name), None)


def summarize(docs: list[tuple[str, dict]]) -> dict:
    """``{"rows": [...], "totals": {label: {...}}, "targets": {...}}`` over ``(name, doc)`` pairs
    of table1.py JSONs (``objects``: each label's objects pooled over the files). A row: file, seed, hardware, date, label, trials, successes,
    first_attempt_successes, nivea (successes, trials; None if the run has no Nivea gel). The
    totals sum each label over the files that have it (``files``: how many). ``targets`` checks
    the first label of the first file (the closed loop in table1.py's order) and is empty if
    there is none."""
    if not docs:
        raise ValueError("no Table I JSON to summarize")
    rows: list[dict] = []
    totals: dict[str, dict] = {}
    for name, doc in docs:
        runs = doc.get("runs")
        if not isinstance(runs, dict) or not runs:
            raise ValueError(f"{name}: not a table1.py JSON (no 'runs')")
        for label, run in runs.items():
            t = run.get("total")
            if not isinstance(t, dict) or "trials" not in t or "successes" not in t:
                raise ValueError(f"{name}: run {label!r} has no total")
            nv = _object(run, NIVEA)
            row = dict(
                file=name,
                seed=doc.get("seed"),
                hardware=doc.get("hardware", "?"),
                date=str(doc.get("date", "?"))[:10],
                label=label,
                trials=int(t["trials"]),
                successes=int(t["successes"]),
                first_attempt_successes=int(t.get("first_attempt_successes", 0)),
                nivea=None if nv is None else (int(nv["successes"]), int(nv["trials"])),
            )
            rows.append(row)
            s = totals.setdefault(
                label,
                dict(files=0, trials=0, successes=0, first_attempt_successes=0, nivea=[0, 0]),
            )
            s["files"] += 1
            for k in ("trials", "successes", "first_attempt_successes"):
                s[k] += row[k]
            if row["nivea"] is not None:
                s["nivea"][0] += row["nivea"][0]
                s["nivea"][1] += row["nivea"][1]
    targets: dict[str, dict] = {}
    main = rows[0]["label"]
    # per object, pooled over the files (in the first file's order of objects)
    objects: dict[str, dict[str, dict]] = {}
    for _, doc in docs:
        for label, run in doc["runs"].items():
            per = objects.setdefault(label, {})
            for o in run.get("objects", []):
                e = per.setdefault(
                    o["name"],
                    dict(name=o["name"], trials=0, successes=0, first_attempt_successes=0),
                )
                e["trials"] += int(o.get("trials", 0))
                e["successes"] += int(o.get("successes", 0))
                e["first_attempt_successes"] += int(o.get("first_attempt_successes", 0))
    s = totals[main]
    if s["trials"]:
        rates = dict(
            overall=s["successes"] / s["trials"],
            first_attempt=s["first_attempt_successes"] / s["trials"],
        )
        if s["nivea"][1]:
            rates["nivea"] = s["nivea"][0] / s["nivea"][1]
        for k, v in rates.items():
            met = v > TARGETS[k] if k == "nivea" else v >= TARGETS[k]
            targets[k] = dict(rate=v, target=TARGETS[k], met=bool(met))
    return dict(
        rows=rows,
        totals=totals,
        targets=targets,
        label=main,
        objects={label: list(per.values()) for label, per in objects.items()},
    )


def to_markdown(summary: dict) -> str:
    """The rows, the totals and the targets as a markdown table and a line."""
    lines = [
        "| file | seed | hardware | date | run | lifted | first attempt | Nivea |",
        "|---|---:|---|---|---|---:|---:|---:|",
    ]
    for r in summary["rows"]:
        nv = "" if r["nivea"] is None else f"{r['nivea'][0]}/{r['nivea'][1]}"
        lines.append(
            f"| {r['file']} | {r['seed']} | {r['hardware']} | {r['date']} | {r['label']} | "
            f"{_frac(r['successes'], r['trials'])} | "
            f"{_frac(r['first_attempt_successes'], r['trials'])} | {nv} |"
        )
    for label, s in summary["totals"].items():
        nv = f"{s['nivea'][0]}/{s['nivea'][1]}" if s["nivea"][1] else ""
        lines.append(
            f"| **total, {s['files']} file{'' if s['files'] == 1 else 's'}** | | | | **{label}** | "
            f"**{_frac(s['successes'], s['trials'])}** | "
            f"**{_frac(s['first_attempt_successes'], s['trials'])}** | **{nv}** |"
        )
    parts = []
    names = dict(overall="lifted", first_attempt="first attempt", nivea="the Nivea gel")
    for k, t in summary["targets"].items():
        op = ">" if k == "nivea" else ">="
        state = "met" if t["met"] else "NOT met"
        parts.append(f"{names[k]} {100 * t['rate']:.1f}% ({op} {100 * t['target']:.0f}%: {state})")
    if parts:
        lines.append("")
        lines.append(f"Targets on **{summary['label']}**'s totals: " + "; ".join(parts) + ".")
    return "\n".join(lines)


def object_table(summary: dict) -> str:
    """Each object's pooled success and first-attempt success per label, beside the paper's
    (known for the Nivea shower gel only)."""
    from benchmarks.table1 import paper_row

    labels = list(summary["objects"])
    head = "| object | paper |" + "".join(f" {lb} | {lb} first |" for lb in labels)
    lines = [head, "|---|---:|" + "---:|---:|" * len(labels)]
    by = {lb: {o["name"]: o for o in summary["objects"][lb]} for lb in labels}
    for o in summary["objects"][labels[0]]:
        n = o["name"]
        row = paper_row(n)
        paper = f"{row[0]}/{row[1]}" if row else ""
        cells = ""
        for lb in labels:
            e = by[lb].get(n)
            if e is None:
                cells += " | |"
            else:
                t = e["trials"]
                cells += f" {_frac(e['successes'], t)} | {_frac(e['first_attempt_successes'], t)} |"
        lines.append(f"| {n} | {paper} |{cells}")
    return "\n".join(lines)


def plot(summary: dict, path: Path) -> None:
    """table1.py's bar plot of the objects' success rates, pooled over the files."""
    from benchmarks.table1 import _plot

    runs = {}
    for lb, objs in summary["objects"].items():
        n = summary["totals"][lb]["files"]
        runs[f"{lb} ({n} file{'' if n == 1 else 's'})"] = {"objects": objs}
    title = "Table I in simulation, pooled (paper: only the Nivea gel's row and the total known)"
    _plot(runs, Path(path), title)


def main(
    paths: tuple[Path, ...],
    /,
    json_path: Path | None = None,
    plot_path: Path | None = None,
    per_object: bool = False,
) -> None:
    """Print the summary of ``paths`` (table1.py JSONs) as markdown. ``--json-path`` also writes
    it as JSON, ``--plot-path`` the pooled per-object bar plot (PNG), ``--per-object`` prints
    the pooled per-object table too."""
    docs = []
    for p in paths:
        try:
            docs.append((Path(p).name, json.loads(Path(p).read_text())))
        except (OSError, ValueError) as e:
            raise SystemExit(f"cannot read Table I JSON {p}: {e}") from e
    try:
        summary = summarize(docs)
    except ValueError as e:
        raise SystemExit(str(e)) from e
    print(to_markdown(summary))
    if per_object:
        print()
        print(object_table(summary))
    if plot_path is not None:
        plot(summary, plot_path)
        print(f"wrote {plot_path}")
    if json_path is not None:
        Path(json_path).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    tyro.cli(main)
