"""Block kinds of the manipulator cases (Maiani et al., energy transfers of CBFs): see
:mod:`testbed.examples.manipulators`.

* ``manipulator_cbf``: CBF-I, -II or -III of the seed's Table I on the ``robot3r`` or ``kuka_lwr`` design model,
  around one or more obstacles (a QP filter: ``fmu = true`` exports it);
* ``manipulator_pd``: the PD nominal with gravity compensation and the closed-loop energy ``S_cl``;
* ``obstacle_clearance``: the measured clearance of the end effector.

The plants are the built-in FMUs ``builtin:robot3r`` and ``builtin:kuka_lwr``.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, config_from_init, register
from testbed.campaign.blocks.filters import FMU_DOC, filter_fmu_block


class ObstacleSpec(BaseModel):
    """A circular (planar robot) or spherical obstacle."""

    model_config = ConfigDict(extra="forbid")

    center: list[float] = Field(min_length=2, max_length=3, description="Centre [m]: (x, y) or (x, y, z).")
    radius: float = Field(gt=0, description="Radius [m].")


_N_JOINTS = {"robot3r": 3, "kuka_lwr": 7}


@register
class ManipulatorCBFConfig(BlockConfigBase):
    """CBF-I (energy zeroing), -II (energy reciprocal) or -III (exponential) of Maiani et al., Table I."""

    kind: Literal["manipulator_cbf"] = "manipulator_cbf"
    is_filter: ClassVar[bool] = True
    robot: Literal["robot3r", "kuka_lwr"] = Field(description="Design model (the plant of builtin:<robot>).")
    cbf: Literal["none", "I", "II", "III"] = Field(
        description="Table I of the seed: I h = beta phi - Ke (eq. 20), II B = 1/phi + Ke/(1+Ke) (eq. 25), III h = "
                    "phi + gamma phi' (eq. 28); 'none' passes the nominal through (the unfiltered reference run; the "
                    "block still outputs phi as b.phi).")
    case: str = Field("", description="A free label of the scenario, to sweep together with q_d and the gains and "
                                      "name in the criteria's 'when'.")
    obstacles: list[ObstacleSpec] = Field(min_length=1, description="Obstacles around the end effector.")
    alpha: float = Field(1.0, gt=0, description="Linear class-K gain [1/s].")
    beta: float = Field(1.0, gt=0, description="beta of CBF-I [J/m^2].")
    gamma: float = Field(1.0, gt=0, description="gamma of CBF-III [s].")
    kappa: float | None = Field(None, gt=0, description="Smooth-min sharpness for several obstacles (eq. 37) "
                                                        "[1/m^2].")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine: true, false or 'auto'.")
    bypass: bool = Field(False, description="Pass the nominal through (the unfiltered reference run; the barrier is "
                                            "still evaluated).")
    fmu: bool | str = Field(False, description=FMU_DOC)

    def make_filter(self, name: str):
        from testbed.examples.manipulators import manipulator_filter

        obs = [o.model_dump() for o in self.obstacles]
        kind = "III" if self.cbf == "none" else self.cbf  # the reference run logs phi through any barrier
        return manipulator_filter(self.robot, kind, obs, alpha=self.alpha, beta=self.beta, gamma=self.gamma,
                                  kappa=self.kappa, compiled=self.compiled, name=name)

    def build(self, name: str, ctx: BuildContext):
        from testbed.filters import SafetyFilterBlock

        bypass = self.bypass or self.cbf == "none"
        if self.fmu is not False:
            return filter_fmu_block(name, self.fmu, lambda: self.make_filter(name), ctx, step_size=self.step_size,
                                    bypass=bypass)
        return SafetyFilterBlock(name, filter=self.make_filter(name), step_size=self.step_size, bypass=bypass)

    def filter_signals(self, name: str) -> dict:
        n = _N_JOINTS[self.robot]
        taus = [f"tau{i + 1}" for i in range(n)]
        return {"status": f"{name}.status", "u": [f"{name}.{t}" for t in taus],
                "u_nom": [f"{name}.{t}_nom" for t in taus], "h": [f"{name}.b.phi"],
                "solve_time": f"{name}.solve_time", "policy": f"{name}.policy"}


def _register() -> None:
    from testbed.examples.manipulators import ManipulatorPD, ObstacleClearance

    config_from_init("manipulator_pd", ManipulatorPD,
                     summary="PD with gravity compensation u = -D q' - P (q - q_d) + G (Maiani et al. eq. 16); "
                             "outputs the torques, Vd, S_cl = Ke + Vd, its largest rise and max |q - q_d|.")
    config_from_init("obstacle_clearance", ObstacleClearance,
                     summary="End-effector clearance from circles/spheres: phi = min |p - c|^2 - r^2 and the "
                             "distance to the surface.")


_register()
