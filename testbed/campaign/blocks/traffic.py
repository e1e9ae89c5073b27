"""Block kinds of multi-aircraft collision avoidance (:mod:`testbed.rta.traffic`, issue 14 item 3).

* ``rta_collision``: a run-time assurance filter per aircraft (inputs: its state, its pilot's command and one
  vector ``t<j>`` per other aircraft, the record the traffic link delivers) that keeps a separation radius:
  escape predictions (level turns right and left, a wings-level climb) against every other aircraft's predicted
  path, distance-based or time-to-collision-based barrier, the pilot's command blended with the best escape at the
  last moment and handed back when it clears; ``bypass = true`` makes it an aircraft that ignores the others
  (the pilot's command passes through, nothing is predicted, and the block is not a safety filter);
* ``traffic_link``: the shared data link that delivers every aircraft's state to the others, sampled and late;
* ``separation_monitor``: the measured separation between every pair of aircraft.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.campaign.blocks.rta import BackupSpec, _RTACommon
from testbed.core.block import PythonBlock
from testbed.core.errors import ConfigurationError


def _collision_backups() -> list[BackupSpec]:
    return [BackupSpec(name="right", bank_deg=60.0, n_pull=3.0, hold_altitude=True),
            BackupSpec(name="left", bank_deg=-60.0, n_pull=3.0, hold_altitude=True),
            BackupSpec(name="climb", bank_deg=0.0, n_pull=3.0, gamma_deg=15.0)]


class _PassThrough(PythonBlock):
    """An aircraft that ignores the others: the pilot's command to the output, and nothing else."""

    def __init__(self, name: str, input_names, input_units, n_traffic: int, step_size=None) -> None:
        from testbed.rta.traffic import traffic_ports

        super().__init__(name, traffic_ports(list(zip(input_names, input_units)), n_traffic, name),
                         [("n_cmd", ""), ("p_cmd", "rad/s"), ("status", ""), ("backup", "")], feedthrough=True,
                         step_size=step_size)
        self._i = (input_names.index("n_cmd_nom"), input_names.index("p_cmd_nom"))

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {0: (self._i[0],), 1: (self._i[1],), 2: (), 3: ()}

    def outputs_at(self, t, u):
        return (u[self._i[0]], u[self._i[1]], 0.0, -1.0)


@register
class RTACollisionConfig(_RTACommon):
    """Collision avoidance for one aircraft among others: predicted escapes against their predicted paths."""

    kind: Literal["rta_collision"] = "rta_collision"
    n_traffic: int = Field(ge=1, description="Other aircraft whose states are inputs t<j>_<field> (j = 1..n).")
    radius_ft: float = Field(500.0, gt=0, description="Separation radius kept from each of them [ft] (3-D).")
    cooperative: bool | list[bool] = Field(True, description="Per other aircraft (or one flag for all): predict it "
                                                           "flying the backup it broadcasts as its intent (straight "
                                                           "on without one), or always straight on (false). The "
                                                           "right-of-way protocol: an aircraft relies on the intents "
                                                           "of those that yield to it, and predicts straight on "
                                                           "those it yields to.")
    traffic_model: Literal["straight", "turn"] = Field("straight", description="Prediction of another aircraft "
                                                       "without an intent: constant velocity ('straight') or its "
                                                       "present turn rate held ('turn', a circular arc).")
    barrier: Literal["distance", "ttc"] = Field("distance", description="Separation barrier: 'distance' "
                                                "(|r| - D) or 'ttc' (|r| - D - ttc_s * closing speed).")
    ttc_s: float = Field(2.0, gt=0, description="Time to collision kept by the 'ttc' barrier [s].")
    bypass: bool = Field(False, description="An aircraft that ignores the others: pass the pilot's command "
                                            "through, predict nothing (not a safety filter then).")
    horizon: float = Field(12.0, gt=0, description="Prediction horizon [s].")
    dt_pred: float = Field(0.25, gt=0, description="RK4 step of the predictions [s].")
    subsamples: int = Field(2, ge=1, description="Margin samples per prediction step.")
    h_on: float = Field(500.0, description="Predicted separation margin [ft] under which the filter starts to act.")
    h_full: float = Field(250.0, description="Predicted margin [ft] under which the escape is applied alone (the "
                                             "design model's error over an escape is to stay within it: with 150 ft "
                                             "the time-to-collision barrier had infeasible steps in non-cooperative "
                                             "crossings, measured).")
    backups: list[BackupSpec] = Field(default_factory=_collision_backups,
                                      description="Escape manoeuvres (default: level turns at 60 deg bank to the "
                                                  "right and to the left, 3 g at most, holding the altitude; a "
                                                  "wings-level 3 g pull to a 15 deg climb).")

    @field_validator("backups")
    @classmethod
    def _some(cls, v):
        if not v:
            raise ValueError("at least one backup manoeuvre is needed")
        return v

    def _config(self, name: str, ctx: BuildContext):
        from testbed.rta.engine import RTAConfig

        return RTAConfig(tuple(b.backup() for b in self.backups), n_traffic=self.n_traffic,
                         radius_ft=self.radius_ft, cooperative=self.cooperative if isinstance(self.cooperative, bool)
                         else tuple(self.cooperative), traffic_model=self.traffic_model, barrier=self.barrier,
                         ttc_s=self.ttc_s if self.barrier == "ttc" else 0.0, **self._common(name, ctx))

    def build(self, name: str, ctx: BuildContext):
        if self.bypass:
            if self.fmu is not False:
                raise ConfigurationError(f"block {name!r}: bypass = true cannot run as an FMU")
            from testbed.rta.engine import RTAFilter

            ref = RTAFilter(self._config(name, ctx), compiled=False)
            return _PassThrough(name, ref.input_names, ref.input_units, self.n_traffic, step_size=self.step_size)
        return super().build(name, ctx)

    def _block(self, name: str, ctx: BuildContext):
        from testbed.rta.traffic import CollisionFilterBlock

        return CollisionFilterBlock(name, self._config(name, ctx), compiled=self.compiled, step_size=self.step_size)

    def filter_signals(self, name: str) -> dict | None:
        return None if self.bypass else super().filter_signals(name)


@register
class TrafficLinkConfig(BlockConfigBase):
    """Shared traffic data link: inputs <a>_<state field> per aircraft; outputs the delivered samples and <a>_age."""

    kind: Literal["traffic_link"] = "traffic_link"
    aircraft: list[str] = Field(min_length=2, description="Aircraft names (port prefixes).")
    period: float = Field(0.1, gt=0, description="Sampling period of each aircraft's state [s].")
    latency: float = Field(0.1, ge=0, description="Delivery delay of a sample [s] (rounded up to the step).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the same numbers as the Python one): "
                                                               "true, false or 'auto'.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.traffic import TrafficLinkBlock

        return TrafficLinkBlock(name, self.aircraft, self.period, self.latency, compiled=self.compiled,
                                step_size=self.step_size)


@register
class SeparationMonitorConfig(BlockConfigBase):
    """Measured separation of every pair of aircraft: inputs <a>_lat, <a>_lon [deg], <a>_h [ft]; outputs min,
    horizontal, vertical, d_<a>_<b> [ft]."""

    kind: Literal["separation_monitor"] = "separation_monitor"
    aircraft: list[str] = Field(min_length=2, description="Aircraft names (port prefixes).")
    encounter: str = Field("", description="Label of the encounter (a swept parameter names the geometry of each run "
                                           "in summary.csv; not used by the block).")
    compiled: bool | Literal["auto"] = Field("auto", description="C engine (the same numbers as the Python one): "
                                                               "true, false or 'auto'.")

    def build(self, name: str, ctx: BuildContext):
        from testbed.rta.traffic import SeparationMonitorBlock

        return SeparationMonitorBlock(name, self.aircraft, compiled=self.compiled, step_size=self.step_size)


__all__ = ["RTACollisionConfig", "SeparationMonitorConfig", "TrafficLinkConfig"]
