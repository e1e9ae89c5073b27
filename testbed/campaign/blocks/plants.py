"""Plant kinds: JSBSim aircraft and FMUs."""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Literal

from pydantic import Field, PrivateAttr, ValidationInfo, model_validator

from testbed.campaign.blocks.base import BlockConfigBase, BuildContext, register
from testbed.core.errors import ConfigurationError


@register
class JSBSimConfig(BlockConfigBase):
    """A JSBSim aircraft; ports are JSBSim properties."""

    kind: Literal["jsbsim"] = "jsbsim"
    aircraft: str = Field(description="Aircraft name: one of the jsbsim package's aircraft (f16, c172x, ...) "
                                      "or one in aircraft_path.")
    aircraft_path: str | None = Field(None, description="Root folder with aircraft/, engine/, systems/ of a custom "
                                                        "aircraft (relative to the campaign file).")
    inputs: list[str] | dict[str, float] = Field(
        default_factory=list, description="Writable properties exposed as input ports, e.g. "
                                          "['fcs/elevator-cmd-norm'], or a table property = value for ports that "
                                          "may stay unconnected (the value is written while nothing feeds them).")
    outputs: list[str] = Field(default_factory=list, description="Properties exposed as output ports, "
                                                                 "e.g. 'aero/alpha-deg'.")
    ic: dict[str, float] = Field(default_factory=dict, description="Initial conditions, 'ic/...' property -> value "
                                                                   "(e.g. 'ic/vc-kts' = 300); over ic_file.")
    ic_file: str | None = Field(None, description="A JSBSim initialization file: the name of one of the "
                                                  "aircraft's own (e.g. 'reset00') or a path (relative to the "
                                                  "campaign file); loaded before ic, which overrides it.")
    properties: dict[str, float] = Field(default_factory=dict, description="Properties written once after load, "
                                                                           "before the initial conditions and the "
                                                                           "trim (e.g. 'fcs/fbw-override' = 1: the "
                                                                           "F-16 is trimmed with its limiter off).")
    trim: Literal["default", "none", "longitudinal", "full", "ground", "pullup", "turn"] = Field(
        "default", description="Trim mode applied after run_ic; 'default' takes the mode from "
                               "aircraft/<name>/aircraft.toml (else longitudinal), 'none' skips the trim.")
    dt: float = Field(1.0 / 120.0, gt=0, description="JSBSim integration step [s]; must divide the block's step.")
    stop_on_ground: bool = Field(True, description="Fail the run when a gear or contact point touches the "
                                                   "ground (JSBSim does not detect crashes).")
    floor_agl_ft: float | None = Field(None, description="Fail the run when the height above ground drops below "
                                                         "this [ft].")
    use_aircraft_data: bool = Field(True, description="Use aircraft/<name>/aircraft.toml (default ICs, trim mode).")
    run_reports: bool = Field(True, description="Keep JSBSim's run-time reports in the block's log (take-off, "
                                                "landing, gear contact, crash detected); false steps it at JSBSim's "
                                                "debug level 0, about 15 % faster per step (an airborne aircraft makes "
                                                "no such report).")

    def build(self, name: str, ctx: BuildContext):
        from testbed.blocks.jsbsim_block import JSBSimBlock

        trim = None if self.trim == "none" else self.trim
        kw = dict(inputs=list(self.inputs), outputs=self.outputs, ic=self.ic, trim=trim, dt=self.dt,
                  step_size=self.step_size, properties=self.properties, stop_on_ground=self.stop_on_ground,
                  floor_agl_ft=self.floor_agl_ft, use_aircraft_data=self.use_aircraft_data,
                  run_reports=self.run_reports)
        if self.ic_file:
            p = Path(self.ic_file)
            own = not p.suffix and len(p.parts) == 1  # a name: the aircraft's own file
            kw["ic_file"] = self.ic_file if own else str(ctx.resolve(self.ic_file))
        if self.aircraft_path:
            kw["aircraft_path"] = str(ctx.resolve(self.aircraft_path))
        return JSBSimBlock(name, self.aircraft, **kw)

    def explicit_inputs(self) -> set[str]:
        return set(self.input_values()) | set(self.properties)


@functools.lru_cache(maxsize=64)
def _model_description_cached(path: str, mtime: float):
    from fmpy import read_model_description

    try:
        return read_model_description(path)
    except Exception:  # noqa: BLE001 - any unreadable FMU: the block's build says what is wrong with it
        return None


def _model_description(path: str):
    try:
        mtime = os.stat(path).st_mtime
    except OSError:
        return None
    return _model_description_cached(path, mtime)


@register
class FMUConfig(BlockConfigBase):
    """An FMU (FMI 2.0 or 3.0, Co-Simulation or Model Exchange)."""

    kind: Literal["fmu"] = "fmu"
    path: str = Field(description="Path of the .fmu (relative to the campaign file), or 'builtin:NAME' for one of "
                                  "the project's FMUs (missile, uam, point_mass, acc, cav, robot3r, kuka_lwr, and "
                                  "the conformance models "
                                  "bouncing_ball, thermostat, stair, types), built on first use.")
    fmi: Literal[2, 3] = Field(2, description="FMI version of a builtin FMU.")
    interface: Literal["cs", "me"] | None = Field(None, description="Co-Simulation or Model Exchange; default CS "
                                                                    "when the FMU has it.")
    inputs: list[str] | None = Field(
        None, description="Variables exposed as inputs (default: every input of a numeric, Boolean or Enumeration "
                          "type; an array is one vector port). An input that stays unconnected holds the value "
                          "start_values gives it (it must be given: an open input is an error).")
    outputs: list[str] | None = Field(None, description="Variables exposed as outputs (default: every output of "
                                                        "those types).")
    start_values: dict[str, float | int | bool | str | list[float | int | bool]] = Field(
        default_factory=dict, description="Parameter and start values by name (a list for an array, hexadecimal "
                                          "digits for a Binary).")
    solver: Literal["rk4", "cvode"] = Field("rk4", description="Model Exchange: fixed-step RK4 at the block's step, "
                                                               "or the variable-step CVode; both locate state "
                                                               "events and handle time events.")
    tolerance: float | None = Field(None, gt=0, description="Relative tolerance of CVode (default 1e-5), passed to "
                                                            "the FMU too.")
    _base_dir: str | None = PrivateAttr(None)

    def builtin(self) -> tuple[str, int, str] | None:
        if self.path.startswith("builtin:"):
            return self.path.removeprefix("builtin:"), self.fmi, self.interface or "cs"
        return None

    def build(self, name: str, ctx: BuildContext):
        from testbed.blocks.fmu_block import FMUBlock

        key = self.builtin()
        if key is not None:
            paths = ctx.extras.get("builtin_fmus", {})
            if key not in paths:
                raise ConfigurationError(f"block {name!r}: builtin FMU {key} was not prepared for this run")
            path = paths[key]
        else:
            path = ctx.resolve(self.path)
        return FMUBlock(name, path, inputs=self.inputs, outputs=self.outputs, start_values=self.start_values,
                        kind=self.interface, step_size=self.step_size, solver=self.solver, tolerance=self.tolerance)

    def input_values(self) -> dict[str, float]:
        return {}  # an FMU's unconnected inputs hold their start_values

    def explicit_inputs(self) -> set[str]:
        return set(self.start_values)

    @model_validator(mode="after")
    def _remember_base_dir(self, info: ValidationInfo):
        # relative paths resolve against the campaign file's folder, which only the caller knows
        self._base_dir = (info.context or {}).get("base_dir")
        return self

    def filter_signals(self, name: str) -> dict | None:
        """An exported safety filter (``testbed export-filter``) keeps its statistics in summary.csv."""
        if self.builtin() is not None:
            return None
        p = Path(self.path).expanduser()
        if not p.is_absolute():
            if self._base_dir is None:
                return None
            p = Path(self._base_dir) / p
        md = _model_description(str(p))
        if md is None:
            return None  # a missing or unreadable FMU is reported when the block is built
        from testbed.blocks.fmu_block import exported_filter_signals

        return exported_filter_signals(md, name, self.inputs, self.outputs)


@register
class PythonClassConfig(BlockConfigBase):
    """Any Block subclass, by import path, with keyword parameters (for user-written blocks).

    A campaign that names a Python block runs that module's code when it is imported, at validation as at
    run time, as pytest runs a conftest.py: use only modules you trust.  Only a class that is a testbed
    ``Block`` subclass is accepted, and that is checked before anything is called.
    """

    kind: Literal["python"] = "python"
    cls: str = Field(alias="class", pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$",
                     description="'package.module:ClassName' of a testbed Block subclass; it is called as "
                                 "ClassName(name, **params). Importing the module runs its code (as a conftest "
                                 "does): name only modules you trust.")
    params: dict = Field(default_factory=dict, description="Keyword arguments of the constructor.")

    def build(self, name: str, ctx: BuildContext):
        import importlib

        from testbed.core.block import Block

        mod, _, attr = self.cls.partition(":")
        try:
            obj = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigurationError(f"block {name!r}: cannot import {self.cls!r}: {exc}") from None
        if not (isinstance(obj, type) and issubclass(obj, Block)):
            raise ConfigurationError(f"block {name!r}: {self.cls!r} is not a testbed Block subclass (it is "
                                     f"{type(obj).__name__} {getattr(obj, '__name__', '')!r}); it was not called")
        try:
            blk = obj(name, **self.params)
        except TypeError as exc:
            raise ConfigurationError(f"block {name!r}: {self.cls}({name!r}, **params) failed: {exc}") from None
        if not isinstance(blk, Block):
            raise ConfigurationError(f"block {name!r}: {self.cls!r} did not return a testbed Block")
        return blk
