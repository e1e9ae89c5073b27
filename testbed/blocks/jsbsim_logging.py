"""Capture of JSBSim's console output through its 1.3 logger API.

JSBSim 1.3 sends every console message (startup banner, XML echo, trim
report, warnings) to one :class:`jsbsim.FGLogger` per thread, registered
with :func:`jsbsim.set_logger`.  ``debug_lvl = 0`` does not silence all of it;
the logger does (measured on the JSBSim 1.3.3 wheel).

A record arrives as ``set_level`` -> optional ``file_location`` -> one or
more ``message`` fragments (with ``format`` hints in between) -> ``flush``.
:class:`LogRouter` assembles the fragments and appends one
:class:`LogMessage` per record to its current ``sink`` (a list owned by a
block).  All JSBSim instances of a thread share the router, so a block points
the sink at its own list before each call into JSBSim; with ``sink = None``
the text goes to ``sys.stdout``, as JSBSim itself would print it.
"""

from __future__ import annotations

import sys
import threading
from typing import NamedTuple

import jsbsim

_LEVEL_NAMES = {int(lv): lv.name for lv in jsbsim.LogLevel}


class LogMessage(NamedTuple):
    """One JSBSim log record.

    Attributes
    ----------
    level : str
        JSBSim severity name: ``BULK``, ``DEBUG``, ``INFO``, ``WARN``,
        ``ERROR``, ``FATAL`` or ``STDOUT`` (plain console output such as the
        trim report).
    text : str
        The message, fragments joined, surrounding newlines removed.
    file : str or None
        XML file the message refers to, when JSBSim gives one.
    line : int or None
        Line in ``file``.
    """

    level: str
    text: str
    file: str | None = None
    line: int | None = None

    def __str__(self) -> str:
        where = f" ({self.file}:{self.line})" if self.file else ""
        return f"[{self.level}] {self.text}{where}"


class LogRouter(jsbsim.FGLogger):
    """The per-thread JSBSim logger: assembles records, routes them to ``sink``.

    Attributes
    ----------
    sink : list of LogMessage or None
        Where finished records go.  ``None`` prints them to ``sys.stdout``.

    Notes
    -----
    The callbacks run inside JSBSim's C++ code; an exception escaping them
    turns into a ``SystemError`` of the unrelated call that logged, so they
    are written not to raise.
    """

    def __init__(self) -> None:
        super().__init__()
        self.sink: list[LogMessage] | None = None
        self._level = 0
        self._parts: list[str] = []
        self._file: str | None = None
        self._line: int | None = None

    def set_level(self, level) -> None:
        """JSBSim's callback: the level of the message that follows.

        Parameters
        ----------
        level : int or jsbsim.LogLevel
            The level.
        """
        self._level = int(level)

    def file_location(self, filename: str, line: int) -> None:
        """JSBSim's callback: the XML file and line the message is about.

        Parameters
        ----------
        filename : str
            The file.
        line : int
            The line.
        """
        self._file, self._line = filename, line

    def format(self, format) -> None:  # noqa: A002 - JSBSim's callback signature
        """JSBSim's callback: terminal formatting (colours), ignored.

        Parameters
        ----------
        format : jsbsim.LogFormat
            The format.
        """

    def message(self, message: str) -> None:
        """JSBSim's callback: a part of the current message.

        Parameters
        ----------
        message : str
            The text.
        """
        self._parts.append(message)

    def flush(self) -> None:
        if not self._parts:
            # JSBSim opens and flushes a log record on every step, almost always empty: keep that path short
            self._file = self._line = None
            return
        parts, self._parts = self._parts, []
        file, line, self._file, self._line = self._file, self._line, None, None
        text = "".join(parts).strip("\n")
        if not text.strip():
            return
        sink = self.sink
        if sink is None:
            sys.stdout.write(text + "\n")
        else:
            sink.append(LogMessage(_LEVEL_NAMES.get(self._level, str(self._level)), text, file, line))


_local = threading.local()


def thread_router() -> LogRouter:
    """Return this thread's :class:`LogRouter`, registering it with JSBSim if needed.

    JSBSim keeps one logger per thread.  If something else replaced ours
    since, it is registered again.
    """
    router = getattr(_local, "router", None)
    if router is None:
        router = _local.router = LogRouter()
    if jsbsim.get_logger() is not router:
        jsbsim.set_logger(router)
    return router


SEVERE = ("WARN", "ERROR", "FATAL")


def format_log(messages, levels=None) -> str:
    """Join messages into one text, one record per line.

    Parameters
    ----------
    messages : iterable of LogMessage
    levels : iterable of str, optional
        Keep only these level names (for example :data:`SEVERE`).  All by default.
    """
    keep = None if levels is None else {lv.upper() for lv in levels}
    return "\n".join(m.text for m in messages if keep is None or m.level in keep)
