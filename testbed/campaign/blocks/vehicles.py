"""Case kinds of the Autenrieb et al. vehicle examples (issue 17): guidance, monitors, plants and filters.

* cooperative missiles (:mod:`testbed.examples.cooperative_missiles`): ``pn_guidance`` (proportional navigation
  to a stationary target), ``separation`` (least pairwise distance of n vehicles); the filters are
  ``cbf_filter`` blocks on a design model written in the campaign file (``model = "expr"``);
* unmanned helicopter in a bounding box (:mod:`testbed.examples.helicopter`): ``robust_box_filter`` (six robust
  CBFs with their joint-feasibility certificate), ``waypoint_pd`` (nominal position controller);
* quadcopter under MRAC (:mod:`testbed.examples.quadcopter`): ``quad_inner_loop`` (attitude and altitude loops,
  mixer); the MRAC and the reference filter are the adaptive kinds;
* formation of agents under MRAC (:mod:`testbed.adaptive.formation`): ``formation_reference`` (slot references),
  ``formation_ebr`` (each agent's reference-level EBR filter against its neighbours).
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, config_from_init, register


def _register() -> None:
    from testbed.adaptive.formation import FormationReference
    from testbed.examples.cooperative_missiles import PNGuidance, SeparationMonitor
    from testbed.examples.helicopter import WaypointPD
    from testbed.examples.quadcopter import QuadInnerLoop

    config_from_init("pn_guidance", PNGuidance,
                     summary="Proportional navigation to a stationary target: inputs x, y, chi; outputs a_cmd, range.")
    config_from_init("separation", SeparationMonitor,
                     summary="Least pairwise distance of n vehicles (inputs x1, y1, .., xn, yn): d, d_min.")
    config_from_init("waypoint_pd", WaypointPD, summary="Nominal 3-axis position PD to a reference (accelerations).")
    config_from_init("quad_inner_loop", QuadInnerLoop,
                     summary="Quadcopter altitude and attitude PID with the + mixer: accelerations to rotor thrusts.")
    config_from_init("formation_reference", FormationReference,
                     summary="Slot references of n agents on a circle that rotates at t_turn (outputs x1, y1, ..).")


_register()


@register
class RobustBoxFilterConfig(BlockConfigBase):
    """Six robust CBFs of a 3-D bounding box on a second-order model in one separable QP, with their
    joint-feasibility certificate (testbed.examples.helicopter)."""

    kind: Literal["robust_box_filter"] = "robust_box_filter"
    is_filter: ClassVar[bool] = True
    box: list[tuple[float, float]] = Field([(0.0, 40.0), (-5.0, 5.0), (5.0, 15.0)],
                                           description="(lo, hi) per axis x, y, z [m].")
    a1: list[float] = Field([0.25, 0.5, 0.5], description="Class-K gain of psi = h' + a1 h per axis [1/s].")
    a2: list[float] = Field([1.0, 1.0, 1.0], description="Class-K gain of psi' >= -a2 psi per axis [1/s].")
    u_max: list[float] = Field([2.63, 2.63, 3.0], description="Acceleration authority per axis [m/s^2].")
    d_max: list[float] = Field([0.5, 0.5, 1.0], description="Input-disturbance bound per axis [m/s^2].")
    damping: list[float] = Field([0.1, 0.1, 0.5], description="Speed damping D of the design model per axis [1/s].")
    bypass: bool = Field(False, description="Pass the nominal command through (barriers still evaluated).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.examples.helicopter import RobustBoxFilterBlock

        return RobustBoxFilterBlock(name, self.box, self.a1, self.a2, self.u_max, self.d_max, self.damping,
                                    self.bypass, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return {"status": f"{name}.status", "u": [f"{name}.a{a}" for a in "xyz"],
                "u_nom": [f"{name}.a{a}_nom" for a in "xyz"],
                "h": [f"{name}.{a}_{s}.h" for a in "xyz" for s in ("lo", "hi")], "solve_time": f"{name}.solve_time",
                "clip": f"{name}.clip"}


@register
class FormationEBRConfig(BlockConfigBase):
    """One agent's reference-level EBR filter against its neighbours (testbed.adaptive.formation); it names the
    agent's mrac block, which must come before it."""

    kind: Literal["formation_ebr"] = "formation_ebr"
    is_filter: ClassVar[bool] = True
    mrac: str = Field(description="Name of the agent's mrac block (defined before this block in [blocks]).")
    neighbours: int = Field(ge=1, description="Number of neighbours (inputs nb1.* .. nbk.*).")
    d_safe: float = Field(0.5, gt=0, description="Separation [m].")
    gamma1: float = Field(1.0, gt=0, description="gamma_1 of H = n . v_rel + gamma_1 h [1/s].")
    gamma0: float = Field(2.0, gt=0, description="EBR gamma_0 [1/s].")
    eps: float = Field(5.0, ge=0, description="EBR eps [1/m].")
    gamma_min: float = Field(0.2, gt=0, description="EBR gamma_min [1/s].")
    r_bounds: list[tuple[float, float]] | None = Field(None, description="Box R per reference [m].")
    bypass: bool = Field(False, description="Pass r* through (adaptive control only); barriers still evaluated.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.adaptive.formation import FormationEBRFilter
        from testbed.core.errors import ConfigurationError

        design = ctx.extras.get("adaptive_designs", {}).get(self.mrac)
        if design is None:
            raise ConfigurationError(f"block {name!r} (formation_ebr): mrac = {self.mrac!r} must name a block of "
                                     "kind 'mrac' defined before it in [blocks]")
        return FormationEBRFilter(name, design, neighbours=self.neighbours, d_safe=self.d_safe, gamma1=self.gamma1,
                                  gamma0=self.gamma0, eps=self.eps, gamma_min=self.gamma_min, r_bounds=self.r_bounds,
                                  bypass=self.bypass, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict:
        return {"status": f"{name}.status", "u": [f"{name}.u.x", f"{name}.u.y"],
                "u_nom": [f"{name}.u_nom.x", f"{name}.u_nom.y"], "h": f"{name}.h",
                "solve_time": f"{name}.solve_time"}
