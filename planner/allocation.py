"""Dwell time per (anchor, beam): the linear program min sum(t) s.t. every harvester's energy."""

from __future__ import annotations

from dataclasses import dataclass

import highspy
import numpy as np
from scipy import sparse

from planner.errors import BadInputError
from planner.highs import quiet_highs, shared_highs


class UnreachableHarvesterError(BadInputError):
    """Some harvester receives no power from any anchor and beam on offer."""

    def __init__(self, indices: list[int]):
        self.indices = indices
        names = ", ".join(f"harvesters.positions[{i}]" for i in indices)
        super().__init__(f"no anchor and beam on offer gives power to {names}")


@dataclass(frozen=True)
class Allocation:
    """LP result: dwell seconds per (anchor, beam), their sum, and the energy rows' duals."""

    dwell_s: np.ndarray  # (M, N)
    total_s: float
    duals: np.ndarray  # (K,) seconds per unit of (energy / requirement)


def allocate(power_w: np.ndarray, requirement_j: np.ndarray) -> Allocation:
    """Least total dwell giving every harvester its requirement, from a (K, M, N) power table."""
    k, m, n = power_w.shape
    unreachable = np.nonzero(power_w.reshape(k, -1).max(axis=1, initial=0.0) <= 0)[0]
    if len(unreachable):
        raise UnreachableHarvesterError([int(i) for i in unreachable])
    return allocate_normalised(power_w.reshape(k, m * n) / np.asarray(requirement_j)[:, None], (m, n))


def allocate_normalised(rate: np.ndarray, shape: tuple[int, int]) -> Allocation:
    """The same LP with rows already divided by the requirement (each harvester needs 1)."""
    # Rows are scaled to a requirement of 1 so that HiGHS sees coefficients near one.
    k, cols = rate.shape
    csc = sparse.csc_matrix(rate)
    solver = _solve(csc, np.ones(cols), np.ones(k), np.full(k, highspy.kHighsInf))
    if solver is None:
        return Allocation(np.full(shape, np.nan), float("inf"), np.zeros(k))
    solution = solver.getSolution()
    dwell = np.maximum(np.asarray(solution.col_value), 0.0).reshape(shape)
    return Allocation(dwell, float(solver.getInfo().objective_function_value),
                      np.maximum(np.asarray(solution.row_dual), 0.0))


def allocate_makespan(rate: np.ndarray, owner: np.ndarray, motion_s: np.ndarray,
                      dwell_weight: float = 1e-3) -> tuple[float, np.ndarray]:
    """Several robots' dwell: min T + dwell_weight sum(t) s.t. every harvester's row of `rate` (K, C),
    already divided by its requirement, reaches 1, and each robot's motion_s[r] plus the dwell of the
    columns it owns (owner[c] = r) stays within T. The makespan T and the columns' dwell, or
    (inf, nan) when no dwell suffices."""
    k, cols = rate.shape
    robots = len(motion_s)
    # Columns: the dwells, then T. Rows: harvesters (>= 1), then robots (dwell - T <= -motion).
    block = sparse.vstack([sparse.csr_matrix(rate),
                           sparse.csr_matrix((np.ones(cols), (np.asarray(owner, int), np.arange(cols))),
                                             shape=(robots, cols))])
    tail = sparse.csr_matrix(np.concatenate([np.zeros(k), -np.ones(robots)])[:, None])
    csc = sparse.hstack([block, tail]).tocsc()
    solver = _solve(csc, np.concatenate([np.full(cols, dwell_weight), [1.0]]),
                    np.concatenate([np.ones(k), np.full(robots, -highspy.kHighsInf)]),
                    np.concatenate([np.full(k, highspy.kHighsInf), -np.asarray(motion_s, float)]))
    if solver is None:
        return float("inf"), np.full(cols, np.nan)
    values = np.maximum(np.asarray(solver.getSolution().col_value), 0.0)
    return float(values[-1]), values[:-1]


def _solve(csc: sparse.csc_matrix, cost: np.ndarray, row_lower: np.ndarray,
           row_upper: np.ndarray) -> highspy.Highs | None:
    """min cost.x s.t. row_lower <= A x <= row_upper, x >= 0, A column-wise: the shared solver holding
    the optimum, or None when there is none."""
    rows, cols = csc.shape
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = cols, rows
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_ = np.zeros(cols)
    lp.col_upper_ = np.full(cols, highspy.kHighsInf)
    lp.row_lower_ = np.asarray(row_lower, float)
    lp.row_upper_ = np.asarray(row_upper, float)
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = csc.indptr.astype(np.int32)
    lp.a_matrix_.index_ = csc.indices.astype(np.int32)
    lp.a_matrix_.value_ = csc.data
    solver = shared_highs()
    solver.passModel(lp)
    solver.run()
    return solver if solver.getModelStatus() == highspy.HighsModelStatus.kOptimal else None


class DwellLp:
    """The dwell LP over a growing pool of columns, solved for any subset with a warm start.

    Local search solves thousands of LPs that differ by one anchor; keeping one HiGHS model and
    switching columns on and off by their bounds lets the dual simplex start from the last basis.
    """

    def __init__(self, rows: int):
        # Presolve would redo its work on the whole pool at every solve.
        self._highs = quiet_highs(presolve="off")
        self._highs.addRows(rows, np.ones(rows), np.full(rows, highspy.kHighsInf), 0,
                            np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
        self._rows = rows
        self._active = np.zeros(0, dtype=bool)

    @property
    def columns(self) -> int:
        """Columns in the pool."""
        return len(self._active)

    def add(self, rate: np.ndarray) -> np.ndarray:
        """Add columns (rows already divided by the requirement), switched off; their indices."""
        rate = np.asarray(rate, float).reshape(self._rows, -1)
        # Column-wise nonzeros by hand: scipy.sparse's constructor costs more than the solve.
        cols, rows = np.nonzero(rate.T)
        count = rate.shape[1]
        starts = np.searchsorted(cols, np.arange(count)).astype(np.int32)
        self._highs.addCols(count, np.ones(count), np.zeros(count), np.zeros(count), len(rows),
                            starts, rows.astype(np.int32), rate[rows, cols])
        first = len(self._active)
        self._active = np.concatenate([self._active, np.zeros(count, dtype=bool)])
        return np.arange(first, first + count)

    def solve(self, columns: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """LP value, the given columns' values and the rows' duals with only `columns` switched on."""
        columns = np.asarray(columns, dtype=np.int32)
        wanted = np.zeros_like(self._active)
        wanted[columns] = True
        on = np.nonzero(wanted & ~self._active)[0].astype(np.int32)
        off = np.nonzero(self._active & ~wanted)[0].astype(np.int32)
        if len(on):
            self._highs.changeColsBounds(len(on), on, np.zeros(len(on)), np.full(len(on), highspy.kHighsInf))
        if len(off):
            self._highs.changeColsBounds(len(off), off, np.zeros(len(off)), np.zeros(len(off)))
        self._active = wanted
        self._highs.run()
        if self._highs.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return float("inf"), np.full(len(columns), np.nan), np.zeros(self._rows)
        solution = self._highs.getSolution()
        values = np.maximum(np.asarray(solution.col_value)[columns], 0.0)
        duals = np.maximum(np.asarray(solution.row_dual), 0.0)
        return float(self._highs.getInfo().objective_function_value), values, duals
