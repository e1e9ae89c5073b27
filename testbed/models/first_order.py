"""Scalar first-order plant ``x' = a x + b u`` (the 1-D state-limit example).

Source: Autenrieb, Fisher, Annaswamy seed
(``cbf-adaptive-flight-control-autenrieb-fisher-annaswamy-2026``), "Further
Examples in MATLAB: 1-D State Limit", and the MATLAB example the slide points
to (J. Autenrieb, GitHub ``1D_MPC_CBF``, "Pointwise CBF Safety Filter"):
``a_p = -1``, ``b_p = 1``, so ``x' = -x + u``.  The slide itself shows only
the title and a plot; the numbers of the example (state interval
``[-0.3, 0.3]``, ``gamma = 20``, ``|u| <= 0.8``, ``x(0) = 0``, desired state
``-1``, nominal ``u = -x + 2 x_d``) come from that published code and belong to
the campaign, not to the plant.
"""

from __future__ import annotations

import casadi as ca

from testbed.models.base import PlantModel, Variable

__all__ = ["FirstOrderPlantModel"]


class FirstOrderPlantModel(PlantModel):
    """``x' = a x + b u``, model name ``"first_order_plant"``.

    State and output ``x``; input ``u``; parameters ``a`` [1/s] (default -1)
    and ``b`` (default 1), both tunable.  Control-affine with ``g = b``.
    """

    def __init__(self) -> None:
        params = [Variable("a", "1/s", -1.0, "pole: x' = a x + b u (seed example: a_p = -1)"),
                  Variable("b", "1/s", 1.0, "input gain (seed example: b_p = 1)")]
        x = ca.SX.sym("x", 1)
        u = ca.SX.sym("u", 1)
        p = ca.SX.sym("p", 2)
        a, b = ca.vertsplit(p)
        f0 = a * x
        g = ca.reshape(b, 1, 1)
        super().__init__(
            "first_order_plant", states=[Variable("x", "", 0.0, "state")], inputs=[Variable("u", "", 0.0, "input")],
            parameters=params, outputs=[Variable("x", "", description="state")], x=x, u=u, p=p,
            f=f0 + g * u, h=ca.SX(x), f0=f0, g=g, description="scalar first-order plant x' = a x + b u",
            source="Autenrieb/Fisher/Annaswamy seed, 1-D State Limit (MATLAB example 1D_MPC_CBF)",
            default_max_step=1e-2, default_step=1e-2)
