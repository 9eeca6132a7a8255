"""HiGHS without its banner: a quiet solver instance and a small dense LP in inequality form."""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import highspy
import numpy as np

INF = highspy.kHighsInf


@contextmanager
def _quiet_stdout():
    # HiGHS prints its banner from C++ straight to file descriptor 1.
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def quiet_highs(**options: bool | float | str) -> highspy.Highs:
    """A new HiGHS instance, made without printing, with these options set."""
    with _quiet_stdout():
        solver = highspy.Highs()
    solver.setOptionValue("output_flag", False)
    for name, value in options.items():
        solver.setOptionValue(name, value)
    return solver


_SHARED: list[highspy.Highs] = []


def shared_highs() -> highspy.Highs:
    """One quiet HiGHS instance per process, for one-off models passed whole."""
    if not _SHARED:
        _SHARED.append(quiet_highs())
    return _SHARED[0]


def solve_dense_lp(cost: np.ndarray, a_ub: np.ndarray, b_ub: np.ndarray,
                   lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
    """argmin cost.x s.t. a_ub x <= b_ub, lower <= x <= upper (inf for none), or None if none.

    For many small LPs where scipy.optimize.linprog's input checks and presolve cost more than
    the simplex itself.
    """
    a_ub = np.asarray(a_ub, float)
    rows, cols = a_ub.shape
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = cols, rows
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_ = np.asarray(lower, float)
    lp.col_upper_ = np.asarray(upper, float)
    lp.row_lower_ = np.full(rows, -INF)
    lp.row_upper_ = np.asarray(b_ub, float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = np.arange(0, rows * cols + 1, cols, dtype=np.int32)
    lp.a_matrix_.index_ = np.tile(np.arange(cols, dtype=np.int32), rows)
    lp.a_matrix_.value_ = a_ub.ravel()
    solver = shared_highs()
    solver.setOptionValue("presolve", "off")
    solver.passModel(lp)
    solver.run()
    ok = solver.getModelStatus() == highspy.HighsModelStatus.kOptimal
    solver.setOptionValue("presolve", "choose")
    return np.asarray(solver.getSolution().col_value) if ok else None
