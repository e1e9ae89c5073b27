"""The events of a JSBSim script, evaluated in Python with the semantics of JSBSim's own ``FGScript::RunScript``.

A JSBSim script (``<runscript>``) names an aircraft and an IC file, a time span and a ``dt``, local properties
and a list of ``<event>`` elements.  ``FGFDMExec.run()`` evaluates the events at the beginning of every frame,
before the models run; each event (read from the JSBSim 1.3 source, ``FGScript.cpp``):

* is triggered when its ``<condition>`` holds and it has not been triggered yet; a ``persistent`` or
  ``continuous`` event is re-armed when the condition fails;
* on triggering, takes for each ``<set>`` the property's current value as its origin, its target (``value``
  or the ``<function>``'s value; ``type = "delta"`` adds it to the origin) and its start time (now +
  ``delay``);
* from its start time on, moves each property: ``action = "FG_STEP"`` to the target at once (a continuous
  event with a function re-evaluates the function every frame), ``"FG_RAMP"`` linearly over ``tc`` seconds,
  ``"FG_EXP"`` as ``1 - exp(-t/tc)``; a value keeps what it was given once the event is done ("held after its
  window");
* notifies once per triggering (its ``<notify>`` properties, printed by JSBSim; recorded by the block).

A trim is an event setting ``simulation/do_simple_trim``: the write runs the trim at that point of the frame,
as in JSBSim.  :class:`ScriptEvents` does the same from Python at each frame, before ``run()``, on the
property nodes of an FDM loaded with the same script stripped of its events, so the aircraft sees the same
writes in the same order as under ``FGFDMExec.run()`` with the script: the trajectories are bit-identical
(tested on several of JSBSim's own scripts).  The arithmetic of the functions is that of JSBSim's
``FGFunction`` (operands combined left to right, the C math library).

What is not supported is refused when the script is read, naming the element: function operations outside
:data:`FUNCTIONS`, tables, ``random``/``urandom``, KML notifications are recorded like others.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from testbed.core.errors import ConfigurationError

#: JSBSim function operations this evaluator implements: name -> (arity or None for n-ary, combine)
_NARY = {
    "sum": lambda v: _fold(v, lambda a, b: a + b),
    "difference": lambda v: _fold(v, lambda a, b: a - b),
    "product": lambda v: _fold(v, lambda a, b: a * b),
    "min": lambda v: _fold(v, min),
    "max": lambda v: _fold(v, max),
    "and": lambda v: 1.0 if all(x != 0.0 for x in v) else 0.0,
    "or": lambda v: 1.0 if any(x != 0.0 for x in v) else 0.0,
    "avg": lambda v: _fold(v, lambda a, b: a + b) / len(v),
}
_UNARY = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos, "atan": math.atan,
    "abs": math.fabs, "sqrt": math.sqrt, "exp": math.exp, "ln": math.log, "log10": math.log10,
    "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
    "floor": math.floor, "ceil": math.ceil, "not": lambda x: 1.0 if x == 0.0 else 0.0,
    "integer": lambda x: float(math.trunc(x)) if math.isfinite(x) else x,
    "toradians": lambda x: x * (math.pi / 180.0), "todegrees": lambda x: x * (180.0 / math.pi),
}
_BINARY = {
    "quotient": lambda a, b: a / b if b != 0.0 else math.copysign(math.inf, a) if a else math.nan,
    "pow": math.pow, "atan2": math.atan2, "mod": math.fmod, "fmod": math.fmod,
    "lt": lambda a, b: float(a < b), "le": lambda a, b: float(a <= b), "gt": lambda a, b: float(a > b),
    "ge": lambda a, b: float(a >= b), "eq": lambda a, b: float(a == b), "nq": lambda a, b: float(a != b),
}
FUNCTIONS = sorted({"property", "value", "ifthen", *_NARY, *_UNARY, *_BINARY})

_COMPARE = {
    "lt": lambda a, b: a < b, "<": lambda a, b: a < b, "le": lambda a, b: a <= b, "<=": lambda a, b: a <= b,
    "gt": lambda a, b: a > b, ">": lambda a, b: a > b, "ge": lambda a, b: a >= b, ">=": lambda a, b: a >= b,
    "eq": lambda a, b: a == b, "==": lambda a, b: a == b, "ne": lambda a, b: a != b, "!=": lambda a, b: a != b,
}


def _fold(vals, op):
    acc = vals[0]
    for v in vals[1:]:
        acc = op(acc, v)
    return acc


def _text(el) -> str:
    return " ".join((el.text or "").split())


def _prop_name(text: str) -> str:
    p = text.strip()
    return p[1:] if p.startswith("/") else p


class _Nodes:
    """Property lookups of one FDM, resolved once (JSBSim late-binds properties that do not exist yet)."""

    def __init__(self, fdm, what: str) -> None:
        self.pm = fdm.get_property_manager()
        self.what = what
        self.used: set[str] = set()

    def late(self, name: str):
        """A node bound at first use (JSBSim binds an event's <set> property when the event first fires)."""
        pm, what = self.pm, self.what

        class Late:
            node = None

            def _n(self):
                if self.node is None:
                    if not pm.hasNode(name):
                        raise ConfigurationError(f"{what}: property {name!r} does not exist when the event fires")
                    self.node = pm.get_node(name)
                return self.node

            def get_double_value(self):
                return self._n().get_double_value()

            def set_double_value(self, v):
                self._n().set_double_value(v)

        self.used.add(name)
        return Late()

    def node(self, name: str):
        name = _prop_name(name)
        if name.startswith("-"):
            raise ConfigurationError(f"{self.what}: negated property {name!r} is not supported")
        if not self.pm.hasNode(name):
            raise ConfigurationError(f"{self.what}: property {name!r} does not exist")
        self.used.add(name)
        return self.pm.get_node(name)


def compile_function(el, nodes: _Nodes) -> Callable[[], float]:
    """A JSBSim ``<function>`` (or any of its operation elements) as a closure returning a float.

    Parameters
    ----------
    el : lxml element
        The element.
    nodes : _Nodes
        The script's property nodes and its name for messages.
    """
    tag = {"p": "property", "v": "value"}.get(el.tag, el.tag)  # JSBSim's short forms
    if tag == "function":
        kids = [c for c in el if isinstance(c.tag, str) and c.tag != "description"]
        if len(kids) != 1:
            raise ConfigurationError(f"{nodes.what}: a <function> must hold one operation, got {len(kids)}")
        return compile_function(kids[0], nodes)
    if tag == "value":
        v = float(_text(el))
        return lambda: v
    if tag == "property":
        get = nodes.node(_text(el)).get_double_value
        return get
    args = [compile_function(c, nodes) for c in el if isinstance(c.tag, str) and c.tag != "description"]
    if tag in _NARY:
        if not args:
            raise ConfigurationError(f"{nodes.what}: <{tag}> needs operands")
        comb = _NARY[tag]
        return lambda: comb([a() for a in args])
    if tag in _UNARY:
        if len(args) != 1:
            raise ConfigurationError(f"{nodes.what}: <{tag}> takes one operand, got {len(args)}")
        fn, (a,) = _UNARY[tag], args
        return lambda: float(fn(a()))
    if tag in _BINARY:
        if len(args) != 2:
            raise ConfigurationError(f"{nodes.what}: <{tag}> takes two operands, got {len(args)}")
        fn, (a, b) = _BINARY[tag], args
        return lambda: float(fn(a(), b()))
    if tag == "ifthen":
        if len(args) != 3:
            raise ConfigurationError(f"{nodes.what}: <ifthen> takes three operands, got {len(args)}")
        c, a, b = args
        return lambda: a() if c() != 0.0 else b()
    raise ConfigurationError(f"{nodes.what}: function operation <{tag}> is not supported by the testbed's script "
                             f"events; supported are {FUNCTIONS}")


def _operand(text: str, nodes: _Nodes) -> Callable[[], float]:
    try:
        v = float(text)
        return lambda: v
    except ValueError:
        return nodes.node(text).get_double_value


def compile_condition(el, nodes: _Nodes) -> Callable[[], bool]:
    """A JSBSim ``<condition>``: test lines ``A op B`` and nested conditions, joined by ``logic`` (AND default).

    Parameters
    ----------
    el : lxml element
        The ``<condition>`` element.
    nodes : _Nodes
        The script's property nodes and its name for messages.
    """
    logic = (el.get("logic") or "AND").upper()
    if logic not in ("AND", "OR"):
        raise ConfigurationError(f"{nodes.what}: condition logic {logic!r} must be AND or OR")
    tests: list[Callable[[], bool]] = []
    for line in (el.text or "").splitlines() + [t for c in el for t in (c.tail or "").splitlines()]:
        words = line.split()
        if not words:
            continue
        if len(words) != 3 or words[1].lower() not in _COMPARE and words[1] not in _COMPARE:
            raise ConfigurationError(f"{nodes.what}: condition test {line.strip()!r} must read 'A op B' with op one "
                                     f"of {sorted(_COMPARE)}")
        a, b = _operand(words[0], nodes), _operand(words[2], nodes)
        op = _COMPARE.get(words[1].lower(), _COMPARE.get(words[1]))
        tests.append(lambda a=a, b=b, op=op: op(a(), b()))
    for c in el:
        if c.tag == "condition":
            tests.append(compile_condition(c, nodes))
        elif isinstance(c.tag, str):
            raise ConfigurationError(f"{nodes.what}: <{c.tag}> inside a condition is not supported")
    if not tests:
        raise ConfigurationError(f"{nodes.what}: empty condition")
    if logic == "AND":
        return lambda: all(t() for t in tests)
    return lambda: any(t() for t in tests)


@dataclass
class _Set:
    prop: str
    node: object
    value: float
    function: Callable[[], float] | None
    delta: bool
    action: str  # "step", "ramp", "exp"
    tc: float
    origin: float = 0.0
    target: float = 0.0
    span: float = 0.0
    transiting: bool = False


@dataclass
class Event:
    """One ``<event>`` of a script, with its run-time state.

    Parameters
    ----------
    name : str
        The event's name.
    condition : callable
        ``condition() -> bool``, the compiled ``<condition>``.
    sets : list
        Its ``<set>`` actions.
    delay : float
        Seconds between the condition becoming true and the actions.
    persistent : bool
        Whether the event re-arms when its condition turns false.
    continuous : bool
        Whether the actions apply on every frame while the condition holds.
    notify : list of str
        Properties printed when the event fires.
    triggered, notified : bool
        Whether it has fired, and whether its notification has been given.
    start_time : float
        Sim time [s] at which it fired.
    count : int
        Notifications so far.
    """

    name: str
    condition: Callable[[], bool]
    sets: list[_Set]
    delay: float = 0.0
    persistent: bool = False
    continuous: bool = False
    notify: list[str] = field(default_factory=list)
    triggered: bool = False
    notified: bool = False
    start_time: float = 0.0
    count: int = 0  # notifications so far


class ScriptEvents:
    """The events of a script on one FDM, run once per frame by :meth:`run` (``FGScript::RunScript``).

    Parameters
    ----------
    run_element : lxml element
        The script's ``<run>``.
    fdm : jsbsim.FGFDMExec
        The FDM the script's (stripped) copy was loaded into.
    what : str
        Name for messages.
    redirect : mapping of str to list, optional
        Properties whose writes go into ``redirect[prop][0]`` instead of the FDM (the command ports of a
        :class:`~testbed.blocks.jsbsim_script.JSBSimScriptBlock`), their origin read from there too.
    """

    def __init__(self, run_element, fdm, what: str, redirect: dict | None = None) -> None:
        self.nodes = nodes = _Nodes(fdm, what)
        self.end_time = float(run_element.get("end", "inf"))
        self.redirect = redirect or {}
        self.events: list[Event] = []
        for i, ev in enumerate(run_element.findall("event")):
            name = ev.get("name") or f"event {i}"
            nodes.what = f"{what}: event {name!r}"
            cond = ev.find("condition")
            if cond is None:
                raise ConfigurationError(f"{nodes.what}: no <condition>")
            sets = []
            for s in ev.findall("set"):
                prop = _prop_name(s.get("name") or "")
                if not prop:
                    raise ConfigurationError(f"{nodes.what}: <set> without a name")
                fn_el = s.find("function")
                if s.get("value") is not None:
                    value, fn = float(s.get("value")), None
                elif fn_el is not None:
                    value, fn = 0.0, compile_function(fn_el, nodes)
                else:
                    raise ConfigurationError(f"{nodes.what}: <set name={prop!r}> has neither value nor function")
                typ = (s.get("type") or "").lower()
                act = (s.get("action") or "").lower()
                action = "ramp" if "ramp" in act else "exp" if "exp" in act else "step"
                tc = float(s.get("tc")) if s.get("tc") else 1.0
                # JSBSim binds a set's property when the event first fires (late binding)
                node = None if prop in self.redirect else nodes.late(prop)
                sets.append(_Set(prop, node, value, fn, "delta" in typ, action, tc))
            delay_el = ev.find("delay")
            delay = float(_text(delay_el)) if delay_el is not None else 0.0
            notify = []
            nt = ev.find("notify")
            if nt is not None:
                for p in nt.findall("property"):
                    name_p = _prop_name(_text(p))
                    nodes.node(name_p)
                    notify.append(name_p)
            self.events.append(Event(name, compile_condition(cond, nodes), sets, delay,
                                     ev.get("persistent") == "true", ev.get("continuous") == "true", notify))
        nodes.what = what

    def _get(self, s: _Set) -> float:
        if s.node is None:
            return self.redirect[s.prop][0]
        return s.node.get_double_value()

    def _put(self, s: _Set, v: float) -> None:
        if s.node is None:
            self.redirect[s.prop][0] = v
        else:
            s.node.set_double_value(v)

    def run(self, now: float) -> bool:
        """One frame at sim time ``now``; False when ``now`` is past the script's end (JSBSim then stops).

        Parameters
        ----------
        now : float
            Sim time [s].
        """
        if now > self.end_time:
            return False
        for ev in self.events:
            if ev.condition():
                if not ev.triggered:
                    for s in ev.sets:
                        s.origin = self._get(s)
                        v = s.function() if s.function is not None else s.value
                        if s.function is not None:
                            s.value = v
                        s.target = s.origin + v if s.delta else v
                        ev.start_time = now + ev.delay
                        s.span = s.target - s.origin
                        s.transiting = True
                ev.triggered = True
            elif ev.persistent or ev.continuous:
                ev.triggered = False
                ev.notified = False
            if now >= ev.start_time and ev.triggered:
                for s in ev.sets:
                    if not s.transiting:
                        continue
                    span = now - ev.start_time
                    if s.action == "ramp":
                        if span <= s.tc:
                            v = span / s.tc * s.span + s.origin
                        else:
                            v = s.target
                            if not ev.continuous:
                                s.transiting = False
                    elif s.action == "step":
                        v = s.target
                        if not ev.continuous:
                            s.transiting = False
                        elif s.function is not None:
                            v = s.function()
                    else:
                        v = (1 - math.exp(-span / s.tc)) * s.span + s.origin
                    self._put(s, v)
                if ev.notify and not ev.notified:
                    ev.notified = True
                    ev.count += 1
                elif not ev.notify and not ev.notified:
                    ev.notified = True
                    ev.count += 1
        return True
