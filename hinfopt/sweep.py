"""Design-space sweeps on any ``concurrent.futures.Executor`` (a Dask cluster unchanged).

:func:`sweep` evaluates ``problem.design_with(point)`` → ``problem.evaluate(design)``
at every point of a grid (or of a list of points), optionally with the ν-gap
robustness certificate of :func:`hinfopt.robustness.robust_stability`.

Order of a grid: the Cartesian product in the order of the grid's keys, the
last key varying fastest (``itertools.product``); rows come back in that
order, whatever the executor. Work is shipped in chunks of ``chunksize``
points (one task per chunk: a design plus an evaluation costs 10–20 ms, a task's
round trip 0.1–0.4 ms on a process pool and 5–20 ms on Dask, so a chunk of
``ceil(n/8)`` points keeps the task handling near 1 %; measured in
``tests/benchmarks/bench_sweep.py``, see ``docs/robustness.md``). A Dask
``client.get_executor()`` submits with ``pure=True``: the same sweep submitted
again while its futures are alive returns the previous rows (equal ones). The
computation of a row does not depend on where it runs, so an executor's rows
equal the serial ones exactly (tested on a 2-worker Dask ``LocalCluster``).
"""

from __future__ import annotations

import itertools
import math
import sys
from concurrent.futures import Executor, as_completed
from typing import Callable, Mapping, Sequence

import numpy as np

from .checks import require_problem

__all__ = ["sweep", "grid_points", "sample_points"]


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(float(v))


def grid_points(problem, grid_or_samples) -> list[dict[str, float]]:
    """The points of a sweep with full parameter names (see :func:`sweep` for the forms)."""
    if isinstance(grid_or_samples, Mapping):
        if not grid_or_samples:
            raise ValueError("grid_or_samples={} is empty; give e.g. {'W1.kp': [50, 70, 100]}")
        keys, axes = [], []
        for k, vals in grid_or_samples.items():
            full = problem.resolve_name(k)
            if full in keys:
                raise ValueError(f"grid_or_samples: parameter {full!r} is given twice (as {k!r} and another name)")
            if isinstance(vals, (str, bytes)) or not isinstance(vals, (Sequence, np.ndarray)) or len(vals) == 0:
                raise ValueError(f"grid_or_samples[{k!r}]={vals!r} must be a non-empty list of numbers")
            if not all(_is_number(v) for v in vals):
                raise ValueError(f"grid_or_samples[{k!r}]={list(vals)!r} must hold finite real numbers only")
            keys.append(full)
            axes.append([float(v) for v in vals])
        return [dict(zip(keys, combo)) for combo in itertools.product(*axes)]
    if isinstance(grid_or_samples, (str, bytes)) or not isinstance(grid_or_samples, Sequence):
        raise TypeError(f"grid_or_samples must be a dict of lists (a grid) or a list of dicts (points), "
                        f"got {type(grid_or_samples).__name__}")
    if len(grid_or_samples) == 0:
        raise ValueError("grid_or_samples=[] is empty; give at least one point, e.g. [{'eps': 0.5}]")
    points = []
    for i, pt in enumerate(grid_or_samples):
        if not isinstance(pt, Mapping):
            raise TypeError(f"grid_or_samples[{i}]={pt!r} must be a dict of parameter values")
        out = {}
        for k, v in pt.items():
            if not _is_number(v):
                raise ValueError(f"grid_or_samples[{i}][{k!r}]={v!r} must be a finite real number")
            out[problem.resolve_name(k)] = float(v)
        points.append(out)
    return points


def sample_points(problem, n: int, *, seed: int = 0,
                  bounds: Mapping[str, tuple[float, float]] | None = None) -> list[dict[str, float]]:
    """``n`` Monte-Carlo points of the tuned variables, uniform in a box, for :func:`sweep`.

    Parameters
    ----------
    problem : Problem
    n : int
        Number of points, >= 1.
    seed : int
        Seed of ``np.random.default_rng``; the same seed gives the same points.
    bounds : mapping name -> (low, high), optional
        Default: the problem's ``[tuning]`` ``lower``/``upper`` bounds.

    Returns
    -------
    list of dict
        Full parameter names, in the order of ``bounds``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n={n!r} must be an integer >= 1")
    if bounds is None:
        if problem.tuning is None:
            raise ValueError(f"problem {problem.name!r} has no [tuning] bounds; give bounds={{'kp': (50, 150), ...}}")
        bounds = {k: (problem.tuning.lower[k], problem.tuning.upper[k]) for k in problem.tuning.lower}
    if not isinstance(bounds, Mapping) or not bounds:
        raise ValueError(f"bounds={bounds!r} must be a non-empty mapping name -> (low, high)")
    box = {}
    for k, b in bounds.items():
        if (not isinstance(b, (tuple, list)) or len(b) != 2 or not all(_is_number(v) for v in b)
                or float(b[0]) > float(b[1])):
            raise ValueError(f"bounds[{k!r}]={b!r} must be (low, high) with finite low <= high")
        box[problem.resolve_name(k)] = (float(b[0]), float(b[1]))
    rng = np.random.default_rng(seed)
    draws = {k: rng.uniform(lo, hi, int(n)) for k, (lo, hi) in box.items()}
    return [{k: float(draws[k][i]) for k in box} for i in range(int(n))]


def _row(problem, index: int, point: dict, robustness: bool) -> dict:
    """One sweep row (plain JSON types). An infeasible point (the synthesis or the
    problem refuses the values) gives a row with ``error`` set and no metrics."""
    from .robustness import robust_stability

    row = {"index": index, "inputs": dict(point), "error": None, "objective": None, "specs_met": False,
           "violation": None, "design": None, "metrics": None}
    try:
        design = problem.design_with(point)
    except ValueError as exc:          # ProblemError is a ValueError
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    ev = problem.evaluate(design).to_dict()
    row.update(objective=ev["objective"], specs_met=ev["specs_met"], violation=ev["violation"],
               metrics=ev["metrics"],
               design={"eps": float(design.eps), "eps_max": float(design.eps_max),
                       "gamma": float(design.gamma), "margin": float(design.margin),
                       "controller_states": int(design.K.nstates)})
    if robustness:
        row["robustness"] = robust_stability(problem, design).to_dict()
    return row


def _run_chunk(problem, start: int, points: list, robustness: bool) -> list[dict]:
    """A chunk of rows (a plain module-level function, so executors can pickle it)."""
    return [_row(problem, start + i, p, robustness) for i, p in enumerate(points)]


def sweep(problem, grid_or_samples, *, executor: Executor | None = None, robustness: bool = False,
          chunksize: int | None = None, progress: bool | Callable[[int, int], None] = False) -> list[dict]:
    """Evaluate ``problem`` over a design-space grid or a list of points.

    Parameters
    ----------
    problem : Problem
        Its ``design_with(values)`` and ``evaluate(design)`` define a row.
    grid_or_samples : dict of lists, or list of dicts
        A grid ``{"W1.kp": [50, 70], "eps": [0.4, 0.5]}`` (Cartesian product,
        last key fastest), or explicit points ``[{"kp": 60, "eps": 0.45}, ...]``
        (e.g. Monte-Carlo samples of the tuned variables). Names are the
        problem's parameter names (:meth:`Problem.parameters`); a bare name
        such as ``"kp"`` is accepted where it matches one full name.
    executor : concurrent.futures.Executor, optional
        Chunks run as ``executor.submit(...)`` tasks (a process pool, or a Dask
        ``client.get_executor()``); ``None`` runs serially.
    robustness : bool
        Add ``row["robustness"]``: the :func:`hinfopt.robustness.robust_stability`
        certificate over the problem's scenarios (``Certificate.to_dict()``).
    chunksize : int, optional
        Points per task; default ``ceil(n/8)`` with an executor (about 4 tasks
        per worker on 2 workers), all points serially.
    progress : bool or callable
        ``True``: a tqdm bar on stderr; a callable is called as
        ``progress(done, total)`` after every chunk.

    Returns
    -------
    list of dict
        One row per point, in order, plain JSON types: ``index``, ``inputs``
        (full names), ``objective``, ``specs_met``, ``violation``, ``metrics``
        (as :meth:`Evaluation.to_dict`), ``design`` (``eps``, ``eps_max``,
        ``gamma``, ``margin``, ``controller_states``), ``error`` (None, or why the
        point has no design, e.g. ``eps`` not below ``eps_max``) and, on request,
        ``robustness``.

    Examples
    --------
    >>> import hinfopt
    >>> rows = sweep(hinfopt.load_problem("index_table"), {"eps": [0.5, 0.8]})
    >>> rows[0]["specs_met"], rows[1]["error"].startswith("ValueError: eps=0.8 is not below eps_max")
    (True, True)
    """
    require_problem(problem)
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor (or None), got {type(executor).__name__}")
    if not isinstance(robustness, bool):
        raise TypeError(f"robustness must be True or False, got {robustness!r}")
    if not (isinstance(progress, bool) or callable(progress)):
        raise TypeError(f"progress must be a bool or a callable progress(done, total), got {progress!r}")
    points = grid_points(problem, grid_or_samples)
    n = len(points)
    if chunksize is None:
        chunksize = n if executor is None else max(1, math.ceil(n / 8))
    if isinstance(chunksize, bool) or not isinstance(chunksize, (int, np.integer)) or chunksize < 1:
        raise ValueError(f"chunksize={chunksize!r} must be an integer >= 1 (or None)")
    chunksize = int(chunksize)
    starts = range(0, n, chunksize)

    bar = None
    if progress is True:
        from tqdm import tqdm
        bar = tqdm(total=n, file=sys.stderr, desc="sweep", unit="point")

    def report(k: int, done: int) -> None:
        if bar is not None:
            bar.update(k)
        elif callable(progress):
            progress(done, n)

    chunks: dict[int, list[dict]] = {}
    done = 0
    try:
        if executor is None:
            for s in starts:
                chunks[s] = _run_chunk(problem, s, points[s:s + chunksize], robustness)
                done += len(chunks[s])
                report(len(chunks[s]), done)
        else:
            futures = {executor.submit(_run_chunk, problem, s, points[s:s + chunksize], robustness): s
                       for s in starts}
            for fut in as_completed(futures):
                rows = fut.result()
                chunks[futures[fut]] = rows
                done += len(rows)
                report(len(rows), done)
    finally:
        if bar is not None:
            bar.close()
    return [row for s in starts for row in chunks[s]]
