"""A safety filter rebuilt with its gains and limits as tunable parameters, for export.

:func:`tunable_filter` rebuilds a :class:`~testbed.filters.SafetyFilter` from
its own definition (the barrier objects, weight, backend, policy and bounds
it was constructed with) on a copy of its design model that has one extra
*tunable* parameter (:meth:`DesignModel.with_parameters`) per constant the
FMU user may want to change at run time:

* ``<barrier>.gamma<i>`` (``<barrier>.gamma`` for relative degree 1): the
  gain of each linear (or power) class-K function of a zeroing CBF / HOCBF
  or a reciprocal CBF;
* ``<barrier>.K<i>``: the gains of an exponential CBF;
* ``<barrier>.h_offset``: a constant added to ``h`` (default 0), i.e. a
  shift of the limit ``h`` encodes (``h = alpha_max - alpha`` with offset
  ``c`` is the limit ``alpha_max + c``); it does not change any relative
  degree;
* ``<clf>.rate``: the decay rate of a CLF row.

The QP-level constants are tunable in every filter already (weights, CLF
penalties, finite input bounds, slack penalty: :attr:`SafetyFilter.tunable_names`),
and so are parameters the design model itself declares tunable (a named
limit such as the missile's ``alpha_max``).  With the default values the
rebuilt filter computes the same rows as the original (only the order of
floating-point operations may differ, at the 1e-16 level).

Refused, with the reason (:class:`ExportError`): a :class:`Backup` policy
with a Python callable (one given as an expression is rebuilt), and backends that exist only in Python when the
active-set enumeration cannot replace them.  Barrier types without gains
of the kinds above (energy, feasibility) are kept with their constants.
"""

from __future__ import annotations

import casadi as ca

from testbed.barriers import CLF, ExponentialCBF, Linear, Power, ReciprocalCBF, ZeroingCBF
from testbed.barriers.cbf import _resolve_h
from testbed.core.errors import ConfigurationError
from testbed.filters.filter import SafetyFilter
from testbed.filters.policies import Backup, ClipNominal, Slack
from testbed.filters.qp import Backend
from testbed.native.cform import ExportError


def _gain_value(g):
    return None if isinstance(g, ca.SX) else float(g)


def _plan(filt: SafetyFilter) -> tuple[list, list]:
    """Tunable parameters to add (name, value, unit, positive) and a per-barrier plan."""
    built = {b.name: b for b in filt.barriers}
    new: list[tuple[str, float, str, bool]] = []
    plans = []
    defs = [(b, False) for b in filt.definition["barriers"]] + [(c, True) for c in filt.definition["clf"]]
    for b, as_clf in defs:
        bb = built[b.name]
        plan = {"barrier": b, "clf": as_clf, "kind": None}
        if isinstance(b, ZeroingCBF):
            r = bb.relative_degree
            alphas = b._alphas(r)
            gains = []
            for i, a in enumerate(alphas, start=1):
                if isinstance(a, (Linear, Power)) and _gain_value(a.gamma) is not None:
                    nm = f"{b.name}.gamma" if r == 1 else f"{b.name}.gamma{i}"
                    new.append((nm, float(a.gamma), "1/s", True))
                    gains.append(nm)
                else:
                    gains.append(None)
            new.append((f"{b.name}.h_offset", 0.0, "", False))
            plan.update(kind="zeroing", r=r, alphas=alphas, gains=gains)
        elif isinstance(b, ExponentialCBF):
            r = bb.relative_degree
            K = bb.info["K"]
            names = [f"{b.name}.K{i}" for i in range(r)]
            for nm, k in zip(names, K):
                new.append((nm, float(k), "", True))
            new.append((f"{b.name}.h_offset", 0.0, "", False))
            plan.update(kind="exponential", r=r, gains=names)
        elif isinstance(b, ReciprocalCBF):
            a = b.alpha
            g = None
            if isinstance(a, Linear) and _gain_value(a.gamma) is not None:
                g = f"{b.name}.gamma"
                new.append((g, float(a.gamma), "1/s", True))
            new.append((f"{b.name}.h_offset", 0.0, "", False))
            plan.update(kind="reciprocal", gain=g)
        elif isinstance(b, CLF):
            if not isinstance(b.rate, ca.SX):
                new.append((f"{b.name}.rate", float(b.rate), "1/s", True))
                plan.update(kind="clf", rate=f"{b.name}.rate")
            else:
                plan.update(kind="clf", rate=None)
        plans.append(plan)
    return new, plans


def _rebuild(plan: dict, model):
    b = plan["barrier"]
    kind = plan["kind"]
    if kind == "zeroing":
        h = _resolve_h(model, b.h, b.kappa, f"barrier {b.name!r}") + model[f"{b.name}.h_offset"]
        alphas = []
        for a, g in zip(plan["alphas"], plan["gains"]):
            if g is None:
                alphas.append(a)
            elif isinstance(a, Power):
                alphas.append(Power(model[g], a.p))
            else:
                alphas.append(Linear(model[g]))
        return ZeroingCBF(h, alphas, name=b.name, relative_degree=plan["r"])
    if kind == "exponential":
        h = model.expr(b.h, f"barrier {b.name!r}") + model[f"{b.name}.h_offset"]
        return ExponentialCBF(h, gains=[model[g] for g in plan["gains"]], name=b.name, relative_degree=plan["r"])
    if kind == "reciprocal":
        h = model.expr(b.h, f"barrier {b.name!r}") + model[f"{b.name}.h_offset"]
        alpha = Linear(model[plan["gain"]]) if plan["gain"] else b.alpha
        return ReciprocalCBF(h, alpha, form=b.form, name=b.name)
    if kind == "clf":
        rate = model[plan["rate"]] if plan["rate"] else b.rate
        return CLF(b.V, rate, penalty=b.penalty, name=b.name)
    return b  # energy, feasibility, ...: kept with their constants


def export_backend(filt: SafetyFilter) -> str:
    """The backend the exported C code uses: the filter's own when it compiles, else the active-set enumeration.

    Parameters
    ----------
    filt : SafetyFilter
        The filter.

    Returns
    -------
    str
        Backend name.
    """
    be = filt.backend
    if be.compilable:
        return be.name
    try:
        probe = SafetyFilter(filt.model, filt.definition["barriers"], clf=filt.definition["clf"] or None,
                             weight=filt.definition["weight"], backend="active_set", policy=_policy(filt),
                             compiled=False, u_min=filt.u_min, u_max=filt.u_max, name=filt.name)
    except ConfigurationError as exc:
        raise ExportError(f"filter {filt.name!r} uses the {be.name} backend, which runs in Python only, and the "
                          f"C active-set enumeration cannot replace it: {exc}") from None
    return probe.backend.name


def _policy(filt: SafetyFilter):
    pol = filt.definition["policy"]
    if isinstance(pol, Backup) and pol.symbolic:
        return Backup(expr=pol.expr)
    if isinstance(pol, Backup):
        raise ExportError(f"filter {filt.name!r} uses a Backup policy: its backup controller is a Python callable "
                          "and cannot be exported; use Slack or ClipNominal")
    if isinstance(pol, Slack):
        return Slack(pol.penalty)
    if isinstance(pol, ClipNominal):
        return ClipNominal()
    raise ExportError(f"filter {filt.name!r}: policy {type(pol).__name__} cannot be exported")


def tunable_filter(filt: SafetyFilter, *, compiled=False) -> SafetyFilter:
    """Rebuild ``filt`` with tunable gains and limit offsets (see the module docstring).

    Parameters
    ----------
    filt : SafetyFilter
        The filter as used in Python.
    compiled : {False, True, "auto"}
        Engine of the rebuilt filter (the exporter only needs its C source, so ``False``).

    Returns
    -------
    SafetyFilter
        Same ports, outputs and default behaviour; :attr:`~SafetyFilter.tunable_names` lists every
        tunable parameter, and the current tunable values of ``filt`` are carried over.
    """
    policy = _policy(filt)
    backend = filt.definition["backend"]
    if isinstance(backend, Backend) or not filt.backend.compilable:
        backend = export_backend(filt)
    new, plans = _plan(filt)
    taken = set(filt.model.param_names) | set(filt.tunable_names)
    clash = sorted(n for n, *_ in new if n in taken)
    if clash:
        raise ExportError(f"filter {filt.name!r}: generated tunable names {clash} collide with existing parameters")
    model = filt.model.with_parameters([n for n, *_ in new], [v for _, v, *_ in new], [u for _, _, u, _ in new],
                                       positive=[n for n, _, _, pos in new if pos])
    barriers = [_rebuild(p, model) for p in plans if not p["clf"]]
    clfs = [_rebuild(p, model) for p in plans if p["clf"]]
    out = SafetyFilter(model, barriers, clf=clfs or None, weight=filt.definition["weight"], backend=backend,
                       policy=policy, compiled=compiled, u_min=filt.u_min, u_max=filt.u_max, name=filt.name,
                       h_units=filt.h_units)
    carried = {k: v for k, v in filt.tunables().items() if k in set(out.tunable_names)}
    if carried:
        out.set_tunables(carried)
    return out
