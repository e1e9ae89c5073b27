"""Prioritized (lexicographic) safety filter for one decision variable: limits in tiers.

With one input and no CLF slack the normal-form QP of :mod:`testbed.filters.qp`
is the projection of ``y = 0`` onto an interval: every unit row ``c_i y >= d_i``
(``c_i = +1`` or ``-1``) is a half-line.  When some limits must win over others
(an envelope protection keeps the structural load factor and the stall angle
of attack before a pitch-attitude limit), the rows carry a tier ``t_i``
(0 = hard, higher = lower priority) and the filter solves the lexicographic
problem tier by tier:

    I_-1 = the input bounds;
    J_t  = the intersection of the tier-t half-lines;
    I_t  = I_{t-1} ∩ J_t                       when it is not empty,
           {the point of I_{t-1} nearest J_t}   otherwise (tier t is relaxed;
                                                when J_t itself is empty, its
                                                midpoint is the target);
    y    = the point of the last I_t nearest 0.

When no tier is relaxed, ``y`` is the exact QP solution (the projection onto
the intersection of all rows), so the tiers change nothing unless limits
conflict.  A relaxed tier 0 (hard limits that no admissible command can meet)
is reported ``infeasible``; with the slack policy the relaxed point is then
the filter's command (the hard rows' violation is spread evenly, the bounds
stay hard), and the policy output says so.  The ``relaxed`` output of the
filter is the bit mask of the relaxed tiers (bit ``t`` for tier ``t``), so a
lower-priority limit given up is counted, never silent.

The C engine runs the same algorithm (``csrc/tb_qp.c``, backend 2).
"""

from __future__ import annotations

import math

import numpy as np

from testbed.core.errors import ConfigurationError
from testbed.filters.qp import PRIMAL_TOL, Backend, QPStructure, Status

#: the largest tier (tiers are bits of the ``relaxed`` output)
MAX_TIER = 30


class PriorityBackend(Backend):
    """Tiered interval projection (see the module docstring); compilable to C.

    Attributes
    ----------
    row_tier : list of int
        Tier of each CBF row, set by the filter from the barriers' ``priority``.
    relaxed : int
        Bit mask of the tiers relaxed by the last :meth:`solve`.
    """

    name = "priority"
    compilable = True

    def __init__(self) -> None:
        self.row_tier: list[int] | None = None
        self.relaxed = 0

    @staticmethod
    def eligibility(struct: QPStructure) -> str | None:
        """``None`` when the tiered projection is exact for ``struct``, else the reason why not."""
        if struct.nd:
            return "the priority backend cannot handle a CLF slack"
        if struct.nz != 1:
            return f"the priority backend needs one decision variable, the filter has {struct.nz}"
        return None

    def prepare(self, struct: QPStructure) -> None:
        super().prepare(struct)
        why = self.eligibility(struct)
        if why is not None:
            raise ConfigurationError(f"priority backend not applicable: {why}")
        tiers = list(self.row_tier) if self.row_tier is not None else [0] * struct.nr
        if len(tiers) != struct.nr or any(not (0 <= int(t) <= MAX_TIER) for t in tiers):
            raise ConfigurationError(f"priority backend: one tier in 0..{MAX_TIER} per row is needed, got {tiers}")
        self.tiers = sorted(set(int(t) for t in tiers))
        self.row_tier = [int(t) for t in tiers]

    def solve(self, C, d, valid):
        st = self.struct
        if not np.all(np.isfinite(C)) or not np.all(np.isfinite(d)):
            return Status.SOLVER_FAILURE, None, []
        lo, hi, lo_i, hi_i = -math.inf, math.inf, -1, -1
        for k in range(st.nb):  # the bounds: always hard
            i = st.nr + k
            c = C[i, 0]
            v = d[i] / c
            if c > 0 and v > lo:
                lo, lo_i = v, i
            elif c < 0 and v < hi:
                hi, hi_i = v, i
        relaxed, status = 0, Status.ACTIVE
        for t in self.tiers:
            tl, th, tl_i, th_i = -math.inf, math.inf, -1, -1
            for r in range(st.nr):
                if self.row_tier[r] != t or not valid[r]:
                    continue
                c = C[r, 0]
                v = d[r] / c
                if c > 0 and v > tl:
                    tl, tl_i = v, r
                elif c < 0 and v < th:
                    th, th_i = v, r
            nl, nh = max(lo, tl), min(hi, th)
            if nl <= nh + PRIMAL_TOL:
                if tl > lo:
                    lo, lo_i = tl, tl_i
                if th < hi:
                    hi, hi_i = th, th_i
                continue
            relaxed |= 1 << t
            if t == self.tiers[0]:
                status = Status.INFEASIBLE
            target = 0.5 * (tl + th) if tl > th else (tl if tl > hi else th)
            y = min(max(target, lo), hi)
            lo = hi = y
            lo_i = hi_i = -1
        self.relaxed = relaxed
        y = min(max(0.0, lo), hi)
        active = [lo_i] if y > 0 and lo_i >= 0 else ([hi_i] if y < 0 and hi_i >= 0 else [])
        return status, np.array([y]), active
