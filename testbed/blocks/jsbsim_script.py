"""A JSBSim script (``<runscript>``) as a block: its aircraft, IC file, time span, events, trims and notifications.

The block loads the script into its FDM the way ``FGFDMExec.load_script`` does (aircraft, IC file, ``dt``, local
properties), with a copy of the script stripped of its events, and evaluates the events itself once per frame
(:class:`~testbed.blocks.jsbsim_events.ScriptEvents`, the semantics of JSBSim's ``FGScript::RunScript``) before
calling ``run()``.  The block's step is the script's ``dt`` (one frame per step).  Run alone, it reproduces the
native loop ``load_script(); run_ic(); while run(): ...`` of the same script bit for bit (the events see the
same property values and write the same values in the same order).

Ports
-----
* outputs: the properties of ``outputs``, every property an event notifies (its ``<notify>``: recorded as
  signals at every step instead of printed once), ``events/<name>`` (how many times the event has notified so
  far) and, for each command of ``commands``, ``script/<property>``: the value the script gives it;
* inputs: each command property of ``commands``.  The script's writes to a command go to its
  ``script/<property>`` output instead of the aircraft, and the aircraft gets what the input brings: connect
  ``script/<p>`` to ``<p>`` directly to fly the script as written (still bit-identical to the native loop), or
  through a filter (``insert`` on that connection) to fly the script with protection.  A trim that moves a
  command (a full trim sets ``fcs/aileron-cmd-norm``) moves the script's value too, as in JSBSim.

An event that writes a command and trims in the same frame sees the command applied after the trim (the
native loop applies it before); the block refuses no such script but says so here.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from pathlib import Path

import jsbsim

from testbed.blocks.aircraft_data import JSBSIM_ROOT, PLAUSIBLE_RANGES
from testbed.blocks.jsbsim_block import unit_of
from testbed.blocks.jsbsim_logging import SEVERE, LogMessage, format_log, thread_router
from testbed.core.block import Block, Port, RunContext
from testbed.core.errors import ConfigurationError, TerminationRequested

#: properties an event may write that are never command ports (the simulation's own switches)
_NOT_COMMANDS = ("simulation/", "ic/", "propulsion/set-running", "testbed/")


def read_script(path: str | Path):
    """Parse a JSBSim script safely (no entities, no DTD, no network); return its root element.

    Parameters
    ----------
    path : str or Path
        The script (XML).
    """
    from lxml import etree

    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"JSBSim script {str(p)!r} does not exist")
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                             huge_tree=False, remove_comments=True)
    try:
        root = etree.fromstring(p.read_bytes(), parser)
    except etree.XMLSyntaxError as exc:
        raise ConfigurationError(f"JSBSim script {p.name!r} is not well-formed XML: {exc}") from None
    doc = root.getroottree().docinfo
    if doc.doctype or doc.internalDTD is not None:
        raise ConfigurationError(f"JSBSim script {p.name!r} declares a DOCTYPE (refused)")
    if root.tag != "runscript":
        raise ConfigurationError(f"{p.name!r} is not a JSBSim script (its root element is <{root.tag}>, not "
                                 "<runscript>)")
    if root.find("run") is None or root.find("use") is None:
        raise ConfigurationError(f"JSBSim script {p.name!r} has no <use> or no <run> element")
    return root


def script_commands(root) -> list[str]:
    """Properties the script's events write that are commands (not ``simulation/...``, ``ic/...``).

    Parameters
    ----------
    root : lxml element
        The script's root element (:func:`read_script`).
    """
    out: list[str] = []
    for s in root.find("run").iter("set"):
        p = (s.get("name") or "").strip().lstrip("/")
        if p and not p.startswith(_NOT_COMMANDS) and p not in out:
            out.append(p)
    return out


def script_frames(root) -> tuple[float, int]:
    """``(dt, frames)``: the script's step and an upper bound of the number of ``run()`` calls of the native loop.

    The block does not rely on it: it runs until JSBSim's ``run()`` returns False (the script's end) and ends
    the run there as ``completed_early``; this bound (the frames until the time, summed as JSBSim sums it,
    passes ``end``, plus one) only sizes a run of the whole script.

    Parameters
    ----------
    root : lxml element
        The script's root element (:func:`read_script`).
    """
    run = root.find("run")
    dt = float(run.get("dt"))
    start, end = float(run.get("start", 0.0)), float(run.get("end"))
    if not (dt > 0 and math.isfinite(end) and end >= start):
        raise ConfigurationError(f"script: <run> needs dt > 0 and a finite end >= start, got dt = {dt}, end = {end}")
    t, n = start, 0
    while True:
        n += 1
        if t > end:
            return dt, n + 1
        t += dt
        if n > 100_000_000:
            raise ConfigurationError("script: more than 1e8 frames")


class JSBSimScriptBlock(Block):
    """A JSBSim script as a block (see the module docstring).

    Parameters
    ----------
    name : str
        Block name.
    script : str or Path
        The script file (one of JSBSim's ``scripts/``, by name, or a path).
    outputs : sequence of str
        Extra properties to record.
    commands : sequence of str or "all", optional
        Properties the script's events write that become ports (``script/<p>`` output, ``<p>`` input);
        ``"all"`` for every command of :func:`script_commands`.  Default: none (the script runs as written).
    aircraft_path : path, optional
        Root folder holding ``aircraft/`` of a custom aircraft (default the jsbsim wheel's data).
    capture_log : bool
        Keep JSBSim's console output in :attr:`log`.
    """

    supports_state = False

    def __init__(self, name: str, script: str | Path, *, outputs: Sequence[str] = (),
                 commands: Sequence[str] | str | None = None, aircraft_path: str | Path | None = None,
                 capture_log: bool = True) -> None:
        p = Path(script)
        if not p.is_file() and (JSBSIM_ROOT / "scripts" / p.name).is_file() and len(p.parts) == 1:
            p = JSBSIM_ROOT / "scripts" / (p.name if p.suffix else p.name + ".xml")
        elif not p.is_file() and len(p.parts) == 1 and (JSBSIM_ROOT / "scripts" / f"{p.name}.xml").is_file():
            p = JSBSIM_ROOT / "scripts" / f"{p.name}.xml"
        self.path = p.resolve()
        self._label = f"JSBSim script block {name!r} ({self.path.name})"
        self.root = read_script(self.path)
        self.dt, self.frames = script_frames(self.root)
        all_cmds = script_commands(self.root)
        if commands == "all":
            commands = all_cmds
        commands = list(commands or [])
        bad = [c for c in commands if c not in all_cmds]
        if bad:
            raise ConfigurationError(f"{self._label}: commands {bad} are not written by the script's events; its "
                                     f"commands are {all_cmds}")
        self.commands = commands
        self.aircraft_path = Path(aircraft_path).resolve() if aircraft_path else None
        self.capture_log = capture_log
        self.log: list[LogMessage] = []
        notify = []
        for nt in self.root.find("run").iter("notify"):
            for pr in nt.findall("property"):
                q = " ".join((pr.text or "").split()).lstrip("/")
                if q and q not in notify:
                    notify.append(q)
        self.notify = notify
        names: list[str] = []
        for i, ev in enumerate(self.root.find("run").findall("event")):
            n = ev.get("name") or f"event {i}"
            names.append(n if n not in names else f"{n} #{i}")  # JSBSim allows two events of one name
        self.event_names = names
        self._out_props = list(dict.fromkeys([*outputs, *notify]))
        self.fdm = None
        # build-time check: load once (names, functions, conditions) in a throw-away folder
        import tempfile

        with tempfile.TemporaryDirectory(prefix="testbed-jsbsim-script-") as tmp:
            fdm, events, _ = self._load(Path(tmp))
            pm = fdm.get_property_manager()
            self._starts = {c: fdm[c] if pm.hasNode(c) else 0.0 for c in commands}
            del fdm, events
            thread_router().sink = None
        in_ports = [Port(c, unit_of(c), self._starts[c], "script command (the aircraft's)") for c in commands]
        out_ports = [Port(q, unit_of(q), 0.0, "JSBSim property") for q in self._out_props]
        out_ports += [Port(f"events/{n}", "", 0.0, "times the event notified so far") for n in self.event_names]
        out_ports += [Port(f"script/{c}", unit_of(c), 0.0, "the script's command") for c in commands]
        super().__init__(name, in_ports, out_ports, step_size=None)

    # -- loading ------------------------------------------------------------------------------------
    def _stripped(self, workdir: Path) -> Path:
        root = copy.deepcopy(self.root)
        run = root.find("run")
        for ev in run.findall("event"):
            run.remove(ev)
        from lxml import etree

        out = workdir / f"testbed_{self.path.name}"
        out.write_bytes(etree.tostring(root, xml_declaration=True, encoding="utf-8"))
        return out

    def _load(self, workdir: Path):
        router = thread_router()
        router.sink = self.log if self.capture_log else None
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_output_path(str(workdir))
        if self.aircraft_path is not None:
            fdm.set_aircraft_path(str(self.aircraft_path / "aircraft"))
        stripped = self._stripped(workdir)
        try:
            ok = fdm.load_script(str(stripped))
        except jsbsim.BaseError as exc:
            raise ConfigurationError(f"{self._label}: loading the script failed: {exc}\n"
                                     f"{format_log(self.log, SEVERE)}") from None
        if not ok:
            raise ConfigurationError(f"{self._label}: loading the script failed\n{format_log(self.log[-8:])}")
        from testbed.blocks.jsbsim_events import ScriptEvents

        redirect = {c: [0.0] for c in self.commands}
        events = ScriptEvents(self.root.find("run"), fdm, self._label, redirect)
        missing = [q for q in self._out_props if not fdm.get_property_manager().hasNode(q)]
        if missing:
            raise ConfigurationError(f"{self._label}: output properties {missing} do not exist")
        return fdm, events, redirect

    # -- lifecycle ----------------------------------------------------------------------------------
    def setup(self, ctx: RunContext) -> None:
        from testbed.core.simulator import _integer_ratio

        if _integer_ratio(ctx.step_size, self.dt) != 1:
            raise ConfigurationError(f"{self._label}: the block's step {ctx.step_size:g} s must be the script's dt "
                                     f"{self.dt:g} s (one frame per step)")
        self.terminate()
        self.log.clear()
        fdm, events, redirect = self._load(Path(ctx.workdir).resolve())
        self.fdm, self.events, self._redirect = fdm, events, redirect
        pm = fdm.get_property_manager()
        if not fdm.run_ic():
            raise ConfigurationError(f"{self._label}: run_ic() failed")
        self._out_nodes = [pm.get_node(q).get_double_value for q in self._out_props]
        missing = [c for c in self.commands if not pm.hasNode(c)]
        if missing:
            raise ConfigurationError(f"{self._label}: command properties {missing} do not exist after run_ic(); "
                                     "a property the script creates later cannot be a port")
        self._cmd_nodes = [pm.get_node(c) for c in self.commands]
        for c, node in zip(self.commands, self._cmd_nodes):
            redirect[c][0] = node.get_double_value()
        self._applied = [n.get_double_value() for n in self._cmd_nodes]  # what the inputs last wrote
        self._t_eval = math.nan
        self._dT = fdm.get_delta_t()
        self._router = thread_router()

    def initialize(self, t0: float) -> None:
        self._router.sink = self.log if self.capture_log else None

    def _evaluate(self, t: float) -> None:
        # the frame's events, once per communication point, before the models run (FGFDMExec::Run)
        if t == self._t_eval:
            return
        self._t_eval = t
        self._router.sink = self.log if self.capture_log else None
        fdm = self.fdm
        # FGFDMExec::Run advances the time first, then runs the script, then the models: the events see the
        # frame's new time (and a trim runs at it); the time is put back for run() to advance it itself
        t_now = fdm.get_sim_time()
        fdm.set_sim_time(t_now + self._dT)
        red, nodes, applied = self._redirect, self._cmd_nodes, self._applied
        for k, c in enumerate(self.commands):
            now = nodes[k].get_double_value()
            if now != applied[k]:
                red[c][0] = now  # JSBSim itself moved the command in the last frame (an engine's starter)
                applied[k] = now
        try:
            self._running = self.events.run(t_now + self._dT)
        finally:
            fdm.set_sim_time(t_now)
        for k, c in enumerate(self.commands):
            now = nodes[k].get_double_value()
            if now != applied[k]:
                red[c][0] = now  # the frame's trim moved the command: the script's value follows, as in JSBSim
                applied[k] = now

    def input_setter(self, which: tuple[int, ...]):
        nodes = [self._cmd_nodes[i] for i in which]
        applied = self._applied
        idx = list(which)

        def setter(values) -> None:
            # only a new value is written: a command property may have a setter with side effects (an engine's
            # starter), which the script, writing it once, triggers once
            for k, node, v in zip(idx, nodes, values):
                if node.get_double_value() != v:
                    node.set_double_value(v)
                applied[k] = v
        return setter

    def output_getter(self, which: tuple[int, ...]):
        n_p, n_e = len(self._out_props), len(self.event_names)
        getters = []
        for j in which:
            if j < n_p:
                getters.append(self._out_nodes[j])
            elif j < n_p + n_e:
                ev = self.events.events[j - n_p]
                getters.append(lambda ev=ev: float(ev.count))
            else:
                c = self.commands[j - n_p - n_e]
                cell = self._redirect[c]
                getters.append(lambda cell=cell: cell[0])
        first = sum(1 for j in which if j < n_p)
        if any(j < n_p for j in which[first:]):
            raise ConfigurationError(f"{self._label}: outputs asked in an unexpected order {which}")
        props, rest = getters[:first], getters[first:]
        evaluate = self._evaluate

        def get(t: float):
            # the state at t is read before the frame's events act (they act at the start of the next frame)
            out = [g() for g in props]
            if rest:
                evaluate(t)
                out += [g() for g in rest]
            return out
        return get

    def do_step(self, t: float, h: float) -> None:
        self._evaluate(t)
        if not self.fdm.run():
            # the script's end (its RunScript returns False once the time passes <run end>): the native loop
            # stops here, and so does the run, as completed_early with every sample kept
            raise TerminationRequested(f"the script's end time {self.events.end_time:g} s was passed (JSBSim "
                                       f"run() returned False at JSBSim time {self.fdm.get_sim_time():.6g} s)", t + h)

    def output_dependencies(self) -> dict[int, tuple[int, ...]]:
        return {j: () for j in range(len(self.outputs))}

    def terminate(self) -> None:
        if self.fdm is not None:
            fdm, self.fdm = self.fdm, None
            self._out_nodes = self._cmd_nodes = None
            del fdm

    def plausible_ranges(self) -> dict[str, tuple[float, float]]:
        names = {p.name for p in self.outputs}
        return {k: v for k, v in PLAUSIBLE_RANGES.items() if k in names}

    def describe(self) -> str:
        return (f"JSBSimScriptBlock {self.name!r} ({self.path.name}: dt = {self.dt:g} s, {self.frames} frames, "
                f"{len(self.event_names)} events, commands {self.commands})")

    def log_text(self, levels=None) -> str:
        """JSBSim's messages of the last run as text.

        Parameters
        ----------
        levels : sequence of str, optional
            The levels kept (``("WARN", "ERROR")``); default every message.

        Returns
        -------
        str
        """
        return format_log(self.log, levels)
