"""Benchmark: sweeps and Monte-Carlo runs on executors, where their overhead goes, and the
ν-gap / disk-margin table of every built-in problem.

Run: ``OPENBLAS_NUM_THREADS=1 python tests/benchmarks/bench_sweep.py [--points N] [--runs N] [--repeat N]``.
``--write-docs`` regenerates the tables of ``docs/robustness.md`` (``hinfopt.robustness.margin_tables``)
and stops.

Prints, against the serial run measured in the same run (the machine is shared: absolute
times drift, ratios hold; the load average is printed before and after):

* the overhead of one executor task: a no-op round trip, the bytes pickled per sweep task
  and per returned chunk, and the cold start of each executor (workers started, hinfopt
  imported, the compiled simulator loaded from numba's cache, one design evaluated);
* wall times and speed-ups of a sweep and a Monte-Carlo run on ``ProcessPoolExecutor(1)``,
  ``ProcessPoolExecutor(2)`` and a 2-worker Dask ``LocalCluster``, warm workers, best of
  ``--repeat``, each checked equal to the serial result. The Dask executor is
  ``client.get_executor(pure=False)``: with the default ``pure=True`` Dask keys a task by its
  arguments and hands back the previous result when the same sweep is submitted again while
  its futures are alive (printed as its own row: a cache hit, not a speed-up);
* the CPU time the workers spent (``psutil``, summed over the worker processes) against the
  serial run's CPU time: ``CPU overhead`` is the work the executor added (pickling, task
  handling, cold caches), ``cores obtained`` = worker CPU / wall time is what the shared
  machine gave the workers. On a machine whose cores other jobs use, the wall-time speed-up
  is bounded by ``cores obtained``, whatever the executor;
* the sweep's time per chunk size on ``ProcessPoolExecutor(2)``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import pickle
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import psutil

import hinfopt
from hinfopt.robustness import margin_tables
from hinfopt.sweep import grid_points, sweep

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "robustness.md"
BEGIN, END = "<!-- begin generated: margin_tables -->\n", "\n<!-- end generated -->"


def write_docs() -> None:
    """Replace the generated block of docs/robustness.md by a fresh computation."""
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + margin_tables() + END + tail)
    print(f"wrote {DOC}")


def timed(fn, repeat: int, pids=()):
    """(result, best wall time of ``repeat`` calls, CPU seconds of that call).

    CPU: of the processes ``pids`` (the workers) plus this one; serially just this one."""
    procs = [psutil.Process(p) for p in pids]

    def cpu() -> float:
        return time.process_time() + sum(sum(p.cpu_times()[:2]) for p in procs)

    best, best_cpu = float("inf"), float("nan")
    for _ in range(repeat):
        c, t = cpu(), time.perf_counter()
        out = fn()
        wall, used = time.perf_counter() - t, cpu() - c
        if wall < best:
            best, best_cpu = wall, used
    return out, best, best_cpu


def same_mc(a, b) -> bool:
    return a.scenario == b.scenario and all(np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True)
                                            for k in a.metrics)


def _noop(x):
    return x


def _warm(_=None) -> int:
    """In a worker: import, load, design, evaluate and simulate once (numba cache load)."""
    problem = hinfopt.load_problem("index_table")
    sweep(problem, {"eps": [0.5]})
    hinfopt.monte_carlo(problem, n_runs=2, seed=1)
    return os.getpid()


def task_overhead(ex, n: int = 200) -> float:
    """Mean wall time of a no-op task round trip (submit, run, result), ``n`` in flight."""
    t = time.perf_counter()
    [f.result() for f in [ex.submit(_noop, i) for i in range(n)]]
    return (time.perf_counter() - t) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=96, help="sweep grid points (kp x eps)")
    ap.add_argument("--runs", type=int, default=2000, help="Monte-Carlo runs")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    ap.add_argument("--write-docs", action="store_true", help="regenerate the tables of docs/robustness.md")
    args = ap.parse_args()
    if args.write_docs:
        write_docs()
        return
    load0 = os.getloadavg()[0]
    problem = hinfopt.load_problem("index_table")
    nk = max(1, args.points // 6)
    grid = {"W1.kp": list(np.linspace(50.0, 150.0, nk)), "eps": [0.35, 0.4, 0.45, 0.5, 0.55, 0.6]}
    n = nk * 6
    design = problem.design()
    R = args.repeat

    _warm()                                          # imports and numba compilation outside every timing
    rows_serial, t_serial, c_serial = timed(lambda: sweep(problem, grid), R)
    mc_serial, t_mc, c_mc = timed(lambda: hinfopt.monte_carlo(problem, design, n_runs=args.runs, seed=1), R)
    point_cost = t_serial / n
    pts = grid_points(problem, grid)
    task_bytes = len(pickle.dumps((problem, 0, pts[:max(1, n // 8)], False)))
    row_bytes = len(pickle.dumps(rows_serial[:max(1, n // 8)]))

    table = [("serial (baseline)", t_serial, c_serial, t_mc, c_mc, True, True)]
    overhead = []
    for workers in (1, 2):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(workers) as ex:
            pids = set(ex.map(_warm, range(4 * workers)))
            cold = time.perf_counter() - t0
            overhead.append((f"ProcessPoolExecutor({workers}), {len(pids)} worker pids", task_overhead(ex), cold))
            r, t, c = timed(lambda: sweep(problem, grid, executor=ex), R, pids)
            m, tm, cm = timed(lambda: hinfopt.monte_carlo(problem, design, n_runs=args.runs, seed=1, executor=ex),
                              R, pids)
        table.append((f"ProcessPoolExecutor({workers})", t, c, tm, cm, r == rows_serial, same_mc(m, mc_serial)))
    try:
        import distributed
    except ImportError:
        distributed = None
        print("(distributed not installed: Dask rows skipped)")
    if distributed is not None:
        t0 = time.perf_counter()
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None, silence_logs=40) as cluster, \
                distributed.Client(cluster) as client:
            client.wait_for_workers(2, timeout=60)
            ex = client.get_executor(pure=False)
            pids = {f.result() for f in [ex.submit(_warm) for _ in range(4)]}
            cold = time.perf_counter() - t0
            overhead.append((f"Dask LocalCluster(2 x 1 thread), {len(pids)} worker pids", task_overhead(ex), cold))
            r, t, c = timed(lambda: sweep(problem, grid, executor=ex), R, pids)
            m, tm, cm = timed(lambda: hinfopt.monte_carlo(problem, design, n_runs=args.runs, seed=1, executor=ex),
                              R, pids)
            table.append(("Dask LocalCluster(2 x 1 thread)", t, c, tm, cm, r == rows_serial, same_mc(m, mc_serial)))
            cached = client.get_executor()                  # pure=True: the same tasks get the same keys
            first = sweep(problem, grid, executor=cached)
            r, t, c = timed(lambda: sweep(problem, grid, executor=cached), 1, pids)
            table.append(("Dask, default pure=True, same sweep again (cache hit)", t, c, float("nan"), float("nan"),
                          r == rows_serial and first == rows_serial, True))

    load1 = os.getloadavg()[0]
    print(f"\nsweep of {n} points (design + evaluate each, {1e3 * point_cost:.1f} ms a point serially), "
          f"Monte Carlo of {args.runs} runs ({1e3 * t_mc / args.runs:.2f} ms a run); best of {R}; "
          f"load average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores\n")
    print("| executor | no-op task round trip | cold start (workers up, first design evaluated) |\n|---|---|---|")
    for name, per_task, cold in overhead:
        print(f"| {name} | {1e3 * per_task:.2f} ms | {cold:.2f} s |")
    print(f"\npickled per sweep task (problem + {max(1, n // 8)} points): {task_bytes} bytes; "
          f"per returned chunk of rows: {row_bytes} bytes; problem alone: {len(pickle.dumps(problem))} bytes\n")
    print("| executor | sweep | speed-up | CPU overhead | cores obtained | Monte Carlo | speed-up | "
          "CPU overhead | cores obtained | rows identical | MC identical |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")

    def cols(wall, cpu, wall0, cpu0) -> str:
        if not np.isfinite(wall):
            return "- | - | - | -"
        return f"{wall:.2f} s | {wall0 / wall:.2f}x | {100 * (cpu / cpu0 - 1):+.0f} % | {cpu / wall:.2f}"

    for name, t, c, tm, cm, same_r, same_m in table:
        print(f"| {name} | {cols(t, c, t_serial, c_serial)} | {cols(tm, cm, t_mc, c_mc)} | "
              f"{'yes' if same_r else 'NO'} | {'yes' if same_m else 'NO'} |")

    print("\nsweep chunk size on ProcessPoolExecutor(2):\n\n| chunksize | tasks | time | speed-up vs serial | "
          "CPU overhead |\n|---|---|---|---|---|")
    with ProcessPoolExecutor(2) as ex:
        pids = set(ex.map(_warm, range(8)))
        for cs in sorted({1, max(1, n // 32), max(1, n // 8), max(1, n // 2)}):
            _, t, c = timed(lambda: sweep(problem, grid, executor=ex, chunksize=cs), R, pids)
            print(f"| {cs} | {-(-n // cs)} | {t:.2f} s | {t_serial / t:.2f}x | {100 * (c / c_serial - 1):+.0f} % |")

    print("\nν-gap certificate and disk margins per scenario (docs/robustness.md):\n")
    t = time.perf_counter()
    text = margin_tables()
    print(text)
    print(f"\n(all problems: {time.perf_counter() - t:.2f} s)")


if __name__ == "__main__":
    main()
