#!/usr/bin/env python3
"""tools/sweep_timing.py: how long one plan took as tm3 sweep -j N and as tm3-sweep
under MPI with K ranks (issue 18), and what K hosts would give, from the runs' own
measured times. It reads the JSON lines of each sweep (tm3 sweep -o) and writes a
Markdown section that tools/results.py puts into results.md when it finds it
(results/sweep_timing.md). Standard library only.

    python3 tools/sweep_timing.py -o docs/results/sweep_timing.md \\
        "tm3 sweep -j 1=j1.jsonl" "tm3 sweep -j 2=j2.jsonl" "mpirun -n 3 tm3-sweep=mpi3.jsonl"

A label may end in @SECONDS: the whole command's wall time (e.g. from /usr/bin/time),
used instead of the span from the first run's start to the last run's end.
"""

import argparse
import json
import statistics
import sys


def load(path):
    recs = {}
    for n, line in enumerate(open(path), 1):
        try:
            r = json.loads(line)
            recs[r["command"]] = r
        except (ValueError, KeyError) as e:
            sys.exit(f"sweep_timing.py: {path}:{n}: not a tm3 sweep record ({e})")
    return list(recs.values())


def schedule(times, k):
    """Makespan of runs taken in order by whichever of k workers is free first."""
    free = [0.0] * k
    for t in times:
        i = min(range(k), key=free.__getitem__)
        free[i] += t
    return max(free)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--note", default="", help="conditions of the measurement, for the text")
    ap.add_argument("runs", nargs="+", help="LABEL[@SECONDS]=FILE.jsonl; the first is the baseline")
    args = ap.parse_args()
    rows = []
    for spec in args.runs:
        label, _, path = spec.rpartition("=")
        total = None
        if "@" in label:
            label, _, secs = label.rpartition("@")
            total = float(secs)
        recs = load(path)
        starts = [r["started"] for r in recs]
        ends = [r["started"] + r["wall_s"] for r in recs]
        span = max(ends) - min(starts)
        rows.append(dict(label=label, recs=recs, total=total if total is not None else span,
                         span=span, wall=sum(r["wall_s"] for r in recs),
                         cpu=sum(r.get("cpu_s") or 0 for r in recs),
                         ok=sum(1 for r in recs if r["ok"]),
                         ranks=len({(r.get("host"), r.get("rank")) for r in recs})))
    base = rows[0]
    out = []
    w = out.append
    n = len(base["recs"])
    w("### How long the results sweep takes\n")
    w(f"The {n} runs of the plan on this machine's 2 cores. *Wall* is the whole "
      "command's (`/usr/bin/time`) where it was measured, else from the first run's start "
      f"to the last one's end. {args.note}\n")
    w("| how | runs (ok) | wall | runs' own wall, summed | CPU (runs with their boards) | vs the first |")
    w("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        w(f"| `{r['label']}` | {len(r['recs'])} ({r['ok']}) | {r['total'] / 60:.2f} min | "
          f"{r['wall'] / 60:.2f} min | {r['cpu'] / 60:.2f} min | {base['total'] / r['total']:.2f}× |")
    w("")
    times = [r["wall_s"] for r in base["recs"]]
    med = statistics.median(times)
    cores = [r["cpu_s"] / r["wall_s"] for r in base["recs"] if r.get("cpu_s") and r["wall_s"] > 0]
    w(f"Per run (`{base['label']}`): median {med:.2f} s, longest {max(times):.1f} s, "
      f"shortest {min(times):.2f} s; a run keeps {statistics.median(cores):.2f} cores busy "
      f"(median CPU ÷ wall of the command with its board and chips).\n")
    w("**What K hosts would give**, from these per-run times: each host runs one board "
      "at a time as fast as this machine ran them one at a time, rank 0 hands the runs "
      "out in plan order to whichever host is free (as tm3-sweep does). The floor is the "
      "longest single run; past it more hosts do not help.\n")
    w("| hosts K | makespan, plan order | makespan, longest first | speed-up |")
    w("|---:|---:|---:|---:|")
    lpt = sorted(times, reverse=True)
    for k in (1, 2, 4, 8, 16, 32, 64):
        a, b = schedule(times, k), schedule(lpt, k)
        w(f"| {k} | {a / 60:.2f} min | {b / 60:.2f} min | {sum(times) / a:.1f}× |")
    w("")
    with open(args.out, "w") as f:
        f.write("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
