"""Safety filters: a QP over the command subject to barrier rows, with interchangeable backends.

* :class:`SafetyFilter` builds the rows of its barriers, chooses a backend
  (:mod:`~testbed.filters.closed_form`, :mod:`~testbed.filters.active_set`,
  :mod:`~testbed.filters.clarabel_backend`), applies an infeasibility policy
  (:class:`Slack`, :class:`ClipNominal`, :class:`Backup`) and runs each step
  either compiled to C (one ctypes call) or in Python.
* :class:`SafetyFilterBlock` wraps a filter as a direct-feedthrough block.
"""

from testbed.filters.active_set import ActiveSetBackend
from testbed.filters.block import SafetyFilterBlock
from testbed.filters.clarabel_backend import ClarabelBackend
from testbed.filters.closed_form import ClosedFormBackend
from testbed.filters.codegen import CompileError, cache_dir
from testbed.filters.filter import SafetyFilter
from testbed.filters.policies import Backup, ClipNominal, InfeasibilityPolicy, Slack
from testbed.filters.qp import Backend, QPStructure, Status
from testbed.filters.result import FilterResult

__all__ = [
    "ActiveSetBackend", "Backend", "Backup", "ClarabelBackend", "ClipNominal", "ClosedFormBackend",
    "CompileError", "FilterResult", "InfeasibilityPolicy", "QPStructure", "SafetyFilter", "SafetyFilterBlock",
    "Slack", "Status", "cache_dir",
]
