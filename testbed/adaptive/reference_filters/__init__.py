"""Reference-level safety filters for adaptive control, one module per form.

Source: Autenrieb, Fisher and Annaswamy, seed
``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``, part 2:
"Safe adaptive controller with open-loop reference model", Theorem 2,
"Error-based relaxation", "EBSB", "EBSF", "Robust safety filters for
Lipschitz-bounded adaptive closed-loop systems".

The block sits between the pilot/autopilot command ``r*`` and the adaptive
controller (:class:`~testbed.adaptive.mrac.MRACBlock`) and chooses the
reference ``r`` the controller tracks::

    min_r |r - r*|^2   s.t.   grad H(x_m) . (A_m z_m + B_m (r - r_trim)) >= -gamma H(x_m) + Delta      (C)

where ``H = psi_{d-1}`` is the last level of the high-order CBF chain of the
barrier ``h`` on the reference model (:mod:`testbed.adaptive.reference_barriers`;
``H = h`` for relative degree 1).  The forms differ in ``gamma``, ``Delta``
and, for EBSF and the robust filter, in the constraint itself:

==========  ==============================================================  ===================
form        constraint                                                      solved by
==========  ==============================================================  ===================
standard    (C) with ``Delta = 0``                                          closed form
buffer      (C) with a static ``Delta > 0``                                 closed form
ebr         (C) with ``gamma(e_h) = gamma_0 exp(-eps e_h) + gamma_min``,    closed form
            ``e_h = h(x_m) - h(x_p)``, ``Delta = 0``
ebsb        (C) with ``Delta = kappa (gamma |e| + d|e|/dt) + delta``        closed form
ebsf        worst-case / nominal interpolation on the *plant* state          closed form (2 rows)
socp        robust Lipschitz condition, second-order cone program           clarabel (Python), tb_socp.c (C)
==========  ==============================================================  ===================

One affine row in ``r`` has the explicit minimizer
``r = r* + max(0, b - a'r*) a / |a|^2`` (two rows: the KKT cases enumerated
in closed form); only the SOCP calls a solver, whose matrices are built once
at construction and whose data are updated in place per step.

Engines (:meth:`ReferenceFilter.use_c_engine`, ``compiled`` of
:func:`make_reference_filter` and of the ``reference_filter`` kind): the Python
code here is the reference; each form also has a C form
(:mod:`testbed.adaptive.cform`: the same arithmetic in the same order, the
SOCP solved by the project's primal-dual interior-point method
``csrc/tb_socp.c``), run in-process and exported as an FMU.  Each form's
docstring states the assumptions under which its guarantee holds; every
guarantee is a continuous-time argument, approximated by the block's step.

Ports (``<r>`` reference names, ``<s>`` state names of the design):

* inputs ``r_star`` / ``r_star.<r>`` (command), ``xm.<s>`` (reference-model
  state from the MRAC block), ``xp.<s>`` (plant state), ``u_fb`` / ``u_fb.<i>``
  and ``theta_r.<r>.<i>`` (the MRAC's present control parts; read by the EBSF
  form and the SOCP form with ``structured = True``, present on every form so
  that one wiring serves a sweep over the forms);
* outputs ``u`` / ``u.<r>`` (the filtered reference, to the controller),
  ``u_nom`` / ``u_nom.<r>`` (``r*``), ``status``
  (:class:`~testbed.metrics.status.FilterStatus`), ``h`` (``h(x_p)``, the
  plant's barrier), ``h_m`` (``h(x_m)``), ``H_p``, ``H_m`` (last chain level),
  ``buffer`` (``Delta``), ``gamma``, ``solve_time`` (s, the filter's
  computation per step), ``track_err`` (``|C x_p - r*|``, the plant's
  tracking error to the command), and form-specific diagnostics.
"""

from __future__ import annotations

from testbed.adaptive.design import MRACDesign
from testbed.adaptive.reference_barriers import ReferenceBarrier
from testbed.adaptive.reference_filters.base import (
    ReferenceFilter,
    project_box_halfspace,
    project_halfspace,
    project_interval,
    project_polytope,
    project_two_halfspaces,
)
from testbed.adaptive.reference_filters.buffer import StaticBufferFilter
from testbed.adaptive.reference_filters.ebr import EBRFilter
from testbed.adaptive.reference_filters.ebsb import EBSBFilter
from testbed.adaptive.reference_filters.ebsf import EBSFFilter
from testbed.adaptive.reference_filters.socp import RobustSOCPFilter
from testbed.adaptive.reference_filters.standard import StandardFilter
from testbed.core.errors import ConfigurationError

__all__ = [
    "FORMS", "FORM_PARAMETERS", "EBRFilter", "EBSBFilter", "EBSFFilter", "ReferenceFilter", "RobustSOCPFilter",
    "StandardFilter", "StaticBufferFilter", "make_reference_filter", "project_box_halfspace", "project_halfspace",
    "project_interval", "project_polytope", "project_two_halfspaces",
]

#: form name -> class
FORMS: dict[str, type[ReferenceFilter]] = {
    "standard": StandardFilter,
    "buffer": StaticBufferFilter,
    "ebr": EBRFilter,
    "ebsb": EBSBFilter,
    "ebsf": EBSFFilter,
    "socp": RobustSOCPFilter,
}

#: keyword parameters each form takes besides ``gamma``, ``r_bounds``, ``step_size``
FORM_PARAMETERS: dict[str, tuple[str, ...]] = {
    "standard": (),
    "buffer": ("delta",),
    "ebr": ("gamma0", "eps", "gamma_min"),
    "ebsb": ("kappa", "delta", "rate_tau"),
    "ebsf": ("w0", "kappa_w"),
    "socp": ("L1", "L2", "M", "rho_w", "slack_weight", "theta_bounds", "structured", "tol", "max_iter"),
}


def make_reference_filter(name: str, form: str, design: MRACDesign, barrier: ReferenceBarrier, *,
                          gamma: float = 1.0, r_bounds=None, step_size=None, compiled: bool | str = False,
                          **params) -> ReferenceFilter:
    """Build the filter of ``form`` (a key of :data:`FORMS`) with its own parameters from ``params``.

    Parameters that are ``None`` are ignored; a parameter the form does not
    take is an error naming the form and what it accepts.  ``compiled`` (True, False, "auto") runs it on
    its C form (:meth:`ReferenceFilter.use_c_engine`).

    Parameters
    ----------
    name : str
        Block name.
    form : str
        ``standard``, ``buffer``, ``ebr``, ``ebsb``, ``ebsf`` or ``socp``.
    design : MRACDesign
        The adaptive controller's design.
    barrier : ReferenceBarrier
        The barrier on the reference model.
    gamma : float
        Class-K gain of the last level [1/s].
    r_bounds : sequence, optional
        The admissible references ``R`` (see :class:`ReferenceFilter`).
    step_size : float, optional
        The block's own step [s].
    compiled : bool or "auto"
        Run the filter on its C form.
    **params
        The form's own parameters (:data:`FORM_PARAMETERS`).

    Returns
    -------
    ReferenceFilter
    """
    if form not in FORMS:
        raise ConfigurationError(f"filter {name!r}: form must be one of {list(FORMS)}, got {form!r}")
    allowed = FORM_PARAMETERS[form]
    extra = {k: v for k, v in params.items() if v is not None and k not in allowed}
    if extra:
        raise ConfigurationError(f"filter {name!r}: form {form!r} takes {list(allowed) or 'no parameters'} "
                                 f"besides gamma and r_bounds, got {sorted(extra)}")
    kw = {k: v for k, v in params.items() if k in allowed and v is not None}
    try:
        blk = FORMS[form](name, design, barrier, gamma=gamma, r_bounds=r_bounds, step_size=step_size, **kw)
    except TypeError as exc:
        raise ConfigurationError(f"filter {name!r} ({form}): {exc}") from None
    if compiled:
        blk.use_c_engine(compiled)
    return blk
