"""Signal kinds: command sources, faults and disturbances, and basic blocks.

The models are generated from the classes' constructors
(:func:`~testbed.campaign.blocks.base.config_from_init`), so the campaign
reference lists exactly their parameters.
"""

from __future__ import annotations

from pydantic import Field

from testbed.blocks import basic, faults, sources
from testbed.campaign.blocks.base import config_from_init


def _csv(name, kw, ctx):
    path = ctx.resolve(kw["path"]).resolve()
    kw["path"] = str(path)
    # a file outside the campaign's folder is not quoted in messages (it may be anything the user can read)
    return sources.CsvSource(name, **kw, quote_contents=path.is_relative_to(ctx.base_dir.resolve()))


def _noise(name, kw, ctx):
    if kw.get("seed") is None:
        kw["seed"] = ctx.block_seed(name)
    return faults.SensorNoise(name, **kw)


# command sources
config_from_init("constant", sources.Constant, summary="Constant output y.")
config_from_init("step", sources.Step, summary="Step at `time`.")
config_from_init("multistep", sources.Multistep, summary="Sequence of pulses of given widths and amplitudes.")
config_from_init("doublet", sources.Doublet, summary="Doublet: +amplitude then -amplitude, each `width` s.")
config_from_init("3211", sources.ThreeTwoOneOne, summary="3-2-1-1 multistep with base pulse width dt.")
config_from_init("ramp", sources.Ramp, summary="Ramp from `start` with `slope`, optionally ending or held.")
config_from_init("chirp", sources.Chirp, summary="Frequency sweep from f0 to f1 Hz over `duration` s.")
config_from_init("csv", sources.CsvSource, factory=_csv, exclude=("quote_contents",),
                 summary="Playback of a CSV file (time column + values).")

# faults and disturbances (input u, output y)
config_from_init("effectiveness_loss", faults.EffectivenessLoss, summary="y = lambda(t) u, lambda drops at t_fault.")
config_from_init("stuck", faults.StuckActuator, summary="Actuator stuck from t_fault on.")
config_from_init("rate_limit", faults.RateLimitedActuator, summary="Rate-limited actuator.")
config_from_init("position_limit", faults.PositionSaturation, summary="Position saturation from t_fault on.")
config_from_init("sensor_bias", faults.SensorBias, summary="Sensor bias from t_fault on.")
config_from_init("sensor_noise", faults.SensorNoise, factory=_noise, exclude=("seed",),
                 extra_fields={"seed": (int | None, Field(None, description="Noise seed; default derived from "
                                                                            "the run seed and the block name."))},
                 summary="Gaussian sensor noise, seeded per run.")

# basic blocks
config_from_init("gain", basic.Gain, summary="y = k u.")
config_from_init("sum", basic.Sum, summary="Signed sum of inputs u1, u2, ...")
config_from_init("saturation", basic.Saturation, summary="y = clip(u, lower, upper).")
config_from_init("convert", basic.Convert, summary="y = u converted to another value type (rounding, saturation): "
                                                    "what a float output needs to feed an integer or Boolean input.")
config_from_init("rate_limiter", basic.RateLimiter, summary="Rate limiter.")
config_from_init("first_order", basic.FirstOrderActuator, summary="First-order lag tau.")
config_from_init("delay", basic.TransportDelay, summary="Pure delay y(t) = u(t - delay) of the sampled input.")
config_from_init("second_order", basic.SecondOrderActuator, summary="Second-order actuator (omega, zeta).")
