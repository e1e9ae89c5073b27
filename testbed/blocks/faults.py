"""Faults and disturbances: blocks placed on a connection, input ``u``, output ``y``, feedthrough.

Put one on an existing wire with
``diagram.insert(fault, on="plant.elevator", input="u", output="y")``; the
blocks upstream and downstream do not change.  Input and output have the same
unit, given by the user.

Fault times follow the switching rule of :mod:`testbed.blocks.sources`: a
fault is active at ``t >= t_fault - TIME_TOL`` (``TIME_TOL = 1e-9`` s), so a
fault at 2.0 s acts *at* the communication point ``t = 2.0``.

==============================  ==================================================
block                           equation (``f = t_fault``)
==============================  ==================================================
:class:`EffectivenessLoss`      ``y = lambda(t) u``, ``lambda`` from 1 to ``lambda_f`` at ``f`` (optional ramp)
:class:`StuckActuator`          ``y = u`` before ``f``, then held at ``u(t_k*)`` (first point ``t_k >= f``)
:class:`RateLimitedActuator`    ``|dy/dt| <= R`` from ``f`` on (state: the last output)
:class:`PositionSaturation`     ``y = clip(u, lower, upper)`` from ``f`` on
:class:`SensorBias`             ``y = u + b(t)``, ``b`` from 0 to ``bias`` at ``f`` (optional ramp)
:class:`SensorNoise`            ``y = u + n_k``, ``n_k ~ N(mean, sigma^2)`` drawn per block step, seeded
:class:`AdditiveDisturbance`    ``y = u + d(t)`` with ``d`` any :class:`~testbed.blocks.sources.Source`
==============================  ==================================================
"""

from __future__ import annotations

import math

import numpy as np

from testbed.blocks.basic import RateLimiter, Saturation, SisoBlock
from testbed.blocks.sources import TIME_TOL, Source
from testbed.core.errors import ConfigurationError

__all__ = [
    "AdditiveDisturbance", "EffectivenessLoss", "PositionSaturation", "RateLimitedActuator", "SensorBias",
    "SensorNoise", "StuckActuator",
]


def _num(block: str, what: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"fault {block!r}: {what} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigurationError(f"fault {block!r}: {what} must be finite, got {v}")
    if positive and v <= 0.0:
        raise ConfigurationError(f"fault {block!r}: {what} must be positive, got {v}")
    if nonneg and v < 0.0:
        raise ConfigurationError(f"fault {block!r}: {what} must be >= 0, got {v}")
    return v


def _t_fault(block: str, t_fault: float | None) -> float:
    """Activation threshold: ``-inf`` (always) for ``None``, else ``t_fault - TIME_TOL``."""
    return -math.inf if t_fault is None else _num(block, "t_fault", t_fault) - TIME_TOL


def _profile(t_on: float, ramp: float, v0: float, v1: float):
    """``v(t)``: ``v0`` before ``t_on``, then ``v1`` (``ramp == 0``) or linearly to ``v1`` over ``ramp`` s."""
    if ramp == 0.0:
        return lambda t: v1 if t >= t_on else v0
    # t_on carries the -TIME_TOL shift; the ramp itself starts at the nominal time
    t_a, dv = t_on + TIME_TOL, v1 - v0
    t_b = t_a + ramp

    def v(t: float) -> float:
        if t <= t_a:
            return v0
        if t >= t_b:
            return v1
        return v0 + dv * (t - t_a) / ramp
    return v


class EffectivenessLoss(SisoBlock):
    """Loss of control effectiveness: ``y = lambda(t) u``.

    ``lambda(t) = 1`` for ``t < t_fault``; with ``ramp_time = 0`` it is
    ``effectiveness`` from ``t_fault`` on; with ``ramp_time = T > 0`` it goes
    linearly, ``lambda = 1 + (effectiveness - 1) (t - t_fault) / T``, and is
    ``effectiveness`` from ``t_fault + T`` on.  This is the diagonal
    ``Lambda`` of the uncertain-input model ``B Lambda u`` (adaptive control
    seed, Autenrieb, Fisher and Annaswamy 2026).

    Parameters
    ----------
    name : str
        Block name.
    t_fault : float
        Fault time, s.
    effectiveness : float
        ``lambda_f``, the remaining effectiveness (0: actuator lost, 0.5: half,
        negative: control reversal).
    ramp_time : float
        Duration of the transition, s (0: a step).
    unit : str
        Unit of ``u`` and ``y``.
    **kwargs
        Passed to :class:`SisoBlock` (``out_unit``, ``u_start``, ``step_size``).
    """

    def __init__(self, name: str, t_fault: float, effectiveness: float, *, ramp_time: float = 0.0,
                 unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.t_fault = _num(name, "t_fault", t_fault)
        self.effectiveness = _num(name, "effectiveness", effectiveness)
        self.ramp_time = _num(name, "ramp_time", ramp_time, nonneg=True)
        lam = _profile(_t_fault(name, t_fault), self.ramp_time, 1.0, self.effectiveness)
        self.effectiveness_at = lam
        self.output = lambda t, u: lam(t) * u  # type: ignore[method-assign]


class StuckActuator(SisoBlock):
    """Actuator stuck from ``t_fault`` on.

    ``y = u`` for ``t < t_fault``.  At the first evaluation ``t_k >= t_fault``
    the block's input ``u(t_k)`` is latched (committed in ``do_step``), and
    ``y = u(t_k)`` from then on.  With ``stuck_value`` given the actuator
    jumps to that value instead (for example a hard-over at the travel limit).

    Parameters
    ----------
    name : str
        Block name.
    t_fault : float
        Fault time, s.
    stuck_value : float, optional
        Position to stick at, in ``unit``; default: where it was.
    unit : str
        Unit of ``u`` and ``y``.
    **kwargs
        Passed to :class:`SisoBlock` (``out_unit``, ``u_start``, ``step_size``).
    """

    def __init__(self, name: str, t_fault: float, *, stuck_value: float | None = None, unit: str = "",
                 **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.t_fault = _num(name, "t_fault", t_fault)
        self.stuck_value = None if stuck_value is None else _num(name, "stuck_value", stuck_value)
        self._t_on = _t_fault(name, t_fault)
        self._held: float | None = None

    def initialize(self, t0: float) -> None:
        self._held = None

    @property
    def held(self) -> float | None:
        """The latched position, or ``None`` before the fault."""
        return self._held

    def output(self, t: float, u: float) -> float:
        held = self._held
        if held is not None:
            return held
        if t >= self._t_on and self.stuck_value is not None:
            return self.stuck_value
        return u

    def update(self, t: float, h: float, u: list[float]) -> None:
        if self._held is None and t >= self._t_on:
            self._held = self.output(t, u[0])


class RateLimitedActuator(RateLimiter):
    """A rate limit that appears at ``t_fault`` (or is always there), ``|y(t) - y_p| <= rate (t - t_p)``.

    Before ``t_fault`` the block passes ``u`` through (tracking its state); from
    ``t_fault`` on it is the :class:`~testbed.blocks.basic.RateLimiter`
    equation with ``(t_p, y_p)`` the previous evaluation::

        y(t) = y_p + min(max(u(t) - y_p, -rate dt), rate dt),   dt = t - t_p

    Parameters
    ----------
    name : str
        Block name.
    rate_limit : float
        Rate limit, ``unit``/s (positive).
    t_fault : float, optional
        Time the limit starts to apply, s; ``None``: from the start.
    unit : str
        Unit of ``u`` and ``y``.
    falling_rate : float, optional
        A different limit for decreasing output, ``unit``/s.
    initial : float, optional
        Output at the first evaluation (default: the input).
    **kwargs
        Passed to :class:`RateLimiter` (``step_size`` and its other keywords).
    """

    def __init__(self, name: str, rate_limit: float, *, t_fault: float | None = None, unit: str = "",
                 falling_rate: float | None = None, initial: float | None = None, **kwargs) -> None:
        self._t_on = _t_fault(name, t_fault)
        super().__init__(name, rate_limit, unit, falling_rate=falling_rate, initial=initial, **kwargs)
        self.t_fault = t_fault
        self.rate_limit = self.rate


class PositionSaturation(Saturation):
    """Reduced travel: ``y = min(max(u, lower), upper)`` from ``t_fault`` on (always when ``None``).

    Parameters
    ----------
    name : str
        Block name.
    lower, upper : float
        Position limits in ``unit``.
    t_fault : float, optional
        Time the limits start to apply, s.
    unit : str
        Unit of ``u`` and ``y``.
    **kwargs
        Passed to :class:`Saturation` (``step_size`` and its other keywords).
    """

    def __init__(self, name: str, lower: float, upper: float, *, t_fault: float | None = None, unit: str = "",
                 **kwargs) -> None:
        self._t_on = _t_fault(name, t_fault)
        super().__init__(name, lower, upper, unit, **kwargs)
        self.t_fault = t_fault


class SensorBias(SisoBlock):
    """A sensor bias: ``y = u + b(t)``, ``b = 0`` before ``t_fault`` and ``bias`` after.

    With ``ramp_time = T > 0`` the bias grows linearly over ``T`` seconds
    (a drift) instead of stepping.

    Parameters
    ----------
    name : str
        Block name.
    bias : float
        Bias, in ``unit``.
    t_fault : float
        Time the bias appears, s (default 0).
    ramp_time : float
        Duration of the growth, s (0: a step).
    unit : str
        Unit of ``u`` and ``y``.
    **kwargs
        Passed to :class:`SisoBlock` (``out_unit``, ``u_start``, ``step_size``).
    """

    def __init__(self, name: str, bias: float, *, t_fault: float = 0.0, ramp_time: float = 0.0,
                 unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.bias = _num(name, "bias", bias)
        self.t_fault = _num(name, "t_fault", t_fault)
        self.ramp_time = _num(name, "ramp_time", ramp_time, nonneg=True)
        b = _profile(_t_fault(name, t_fault), self.ramp_time, 0.0, self.bias)
        self.bias_at = b
        self.output = lambda t, u: u + b(t)  # type: ignore[method-assign]


class SensorNoise(SisoBlock):
    """Additive Gaussian sensor noise, seeded: ``y = u + n_k``.

    ``n_k = mean + sigma z_k`` with ``z_k`` standard normal from
    ``numpy.random.default_rng(seed)``; one sample is drawn per block step
    and held over it (``n_0`` at the start time, a new one after every
    ``do_step``).  The generator is re-created at every ``initialize``, so a
    run is reproducible: the same seed gives the same sequence, whatever the
    run length.  Before ``t_start`` the noise is zero, but samples are still
    drawn, so the sequence after ``t_start`` does not depend on it.

    Parameters
    ----------
    name : str
        Block name.
    sigma : float
        Standard deviation, in ``unit`` (``>= 0``).
    seed : int or numpy.random.SeedSequence
        Seed of the generator.
    mean : float
        Mean, in ``unit``.
    t_start : float, optional
        Time the noise starts, s.
    unit : str
        Unit of ``u`` and ``y``.
    **kwargs
        Passed to :class:`SisoBlock` (``out_unit``, ``u_start``, ``step_size``).
    """

    _CHUNK = 1024

    def __init__(self, name: str, sigma: float, seed: int | np.random.SeedSequence, *, mean: float = 0.0,
                 t_start: float | None = None, unit: str = "", **kwargs) -> None:
        super().__init__(name, unit, **kwargs)
        self.sigma = _num(name, "sigma", sigma, nonneg=True)
        self.mean = _num(name, "mean", mean)
        if seed is None or isinstance(seed, bool) or not isinstance(seed, (int, np.integer, np.random.SeedSequence)):
            raise ConfigurationError(f"fault {name!r}: seed must be an int or SeedSequence, got {seed!r}")
        self.seed = seed
        self.t_start = t_start
        self._t_on = _t_fault(name, t_start)
        self._rng: np.random.Generator | None = None
        self._buf: list[float] = []
        self._i = 0
        self._n = 0.0
        self.initialize(0.0)

    def initialize(self, t0: float) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._buf, self._i = [], 0
        self._n = self._draw()

    def _draw(self) -> float:
        if self._i >= len(self._buf):
            assert self._rng is not None
            self._buf = (self.mean + self.sigma * self._rng.standard_normal(self._CHUNK)).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v

    @property
    def current(self) -> float:
        """The noise sample held over the current step, in ``unit``."""
        return self._n

    def output(self, t: float, u: float) -> float:
        return u + self._n if t >= self._t_on else u

    def update(self, t: float, h: float, u: list[float]) -> None:
        self._n = self._draw()

    def sequence(self, n: int) -> np.ndarray:
        """The first ``n`` noise samples this block produces, shape ``(n,)`` (does not disturb a run).

        Parameters
        ----------
        n : int
            Number of samples.

        Returns
        -------
        ndarray, shape (n,)
            In the block's unit.
        """
        rng = np.random.default_rng(self.seed)
        out = np.empty(0)
        while out.size < n:
            out = np.concatenate([out, self.mean + self.sigma * rng.standard_normal(self._CHUNK)])
        return out[:n]


class AdditiveDisturbance(SisoBlock):
    """A disturbance added on a connection: ``y = u + gain d(t)``, ``d`` from a source.

    The source is used as a function of time (it is not a block of the
    diagram).  Its unit must be the connection's, or empty.

    Parameters
    ----------
    name : str
        Block name.
    source : Source
        The disturbance signal (a step, chirp, CSV playback, sum, ...).
    unit : str, optional
        Unit of ``u`` and ``y`` (default the source's).
    gain : float
        Factor on the source.
    **kwargs
        Passed to :class:`SisoBlock` (``out_unit``, ``u_start``, ``step_size``).
    """

    def __init__(self, name: str, source: Source, *, unit: str | None = None, gain: float = 1.0,
                 **kwargs) -> None:
        if not isinstance(source, Source):
            raise ConfigurationError(f"fault {name!r}: source must be a Source block, got {source!r}")
        unit = source.unit if unit is None else unit
        if source.unit and source.unit != unit:
            raise ConfigurationError(
                f"fault {name!r}: source {source.name!r} is in {source.unit!r} but the connection is in {unit!r}"
            )
        super().__init__(name, unit, **kwargs)
        self.source = source
        self.gain = k = _num(name, "gain", gain)
        d = source._fn
        if k == 1.0:
            self.output = lambda t, u: u + d(t)  # type: ignore[method-assign]
        else:
            self.output = lambda t, u: u + k * d(t)  # type: ignore[method-assign]
