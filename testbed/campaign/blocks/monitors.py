"""Monitor kinds of the seed cases: signals that turn a claim about a whole trajectory into a number.

* ``monotone`` (:class:`testbed.filters.monitor.MonotoneMonitor`): the largest move of a signal against its
  expected direction, so that "x approaches the limit monotonically" is ``max reversal <= 0``.
"""

from __future__ import annotations

from testbed.campaign.blocks.base import config_from_init


def _register() -> None:
    from testbed.filters.monitor import MonotoneMonitor

    config_from_init("monotone", MonotoneMonitor,
                     summary="Largest reversal of u against an expected direction (decreasing or increasing).")


_register()
