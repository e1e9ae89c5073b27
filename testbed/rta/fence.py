"""Geofence zones: convex keep-in and keep-out polygons with altitude bands, composed by smooth extrema.

A zone is a convex polygon in the north-east plane [m] with an altitude band
[ft].  Its barrier is built from half-planes and half-spaces (distances in
ft, positive on the safe side):

* edge ``i`` of a polygon: ``d_i = n_i . (p - p_i) / 0.3048`` with ``n_i`` the
  unit normal pointing into the polygon (vertices counter-clockwise in the
  north-east plane are reordered automatically);
* band: ``h - h_lo`` and ``h_hi - h``.

A keep-in zone is the intersection of its half-planes and band, so its barrier
is the smooth minimum of all of them; a keep-out zone is the union of the
outside of its half-planes and band, so its barrier is the smooth maximum of
``-d_i``, ``h_lo - h`` and ``h - h_hi``; the fence is the smooth minimum over
its zones.  The smooth minimum is the log-sum-exp of
:func:`testbed.barriers.compose.smooth_min` (Maiani et al., eq. 37, after Molnar
and Ames), ``-(1/kappa) ln sum exp(-kappa h_i)``, which is below the minimum
(conservative) and within ``ln(N)/kappa`` of it; the smooth maximum is
``(1/kappa) ln sum exp(kappa h_i) - ln(N)/kappa``, below the maximum for the
same reason.  Corners of a polygon are rounded inwards by about ``1/kappa``.

Orbits (the geofence and collision backups end in a steady turn): a circle of
radius ``R`` around ``c`` is inside a keep-in polygon if every half-plane
distance of ``c`` is at least ``R``, and outside a convex keep-out polygon if
one outward distance of ``c`` is at least ``R``; so the circle's barrier is the
same composition evaluated at the centre with every edge distance reduced by
``R`` (:meth:`Fence.margin` with ``radius``).  Its speed falls in a sustained
turn, so the real path spirals inside that circle (curvature increasing along
the path: nested osculating circles), which keeps the test conservative.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["Fence", "Zone", "smooth_max", "smooth_min"]

FT = 0.3048


def smooth_min(values: Sequence[float], kappa: float) -> float:
    """``-(1/kappa) ln sum exp(-kappa v)``: a smooth lower bound of the minimum, within ``ln(N)/kappa`` of it.

    Evaluated shifted by the minimum, so that it never overflows.

    Parameters
    ----------
    values : sequence of float
        The N values (here distances [ft]), N >= 1.
    kappa : float
        Sharpness [1 / unit of the values], > 0.

    Returns
    -------
    float
        In the unit of the values; the value itself when N = 1.
    """
    m = min(values)
    if len(values) == 1:
        return m
    return m - math.log(sum(math.exp(-kappa * (v - m)) for v in values)) / kappa


def smooth_max(values: Sequence[float], kappa: float) -> float:
    """``(1/kappa) ln sum exp(kappa v) - ln(N)/kappa``: a smooth lower bound of the maximum.

    Parameters
    ----------
    values : sequence of float
        The N values (here distances [ft]), N >= 1.
    kappa : float
        Sharpness [1 / unit of the values], > 0.

    Returns
    -------
    float
        In the unit of the values, within ``ln(N)/kappa`` below the maximum; the value itself when N = 1.
    """
    m = max(values)
    if len(values) == 1:
        return m
    return m + (math.log(sum(math.exp(kappa * (v - m)) for v in values)) - math.log(len(values))) / kappa


@dataclass(frozen=True)
class Zone:
    """A convex polygon with an altitude band.

    Parameters
    ----------
    kind : {"keep_in", "keep_out"}
    vertices : sequence of (north, east)
        Polygon corners [m], at least 3, convex, in either orientation.
    floor_ft, ceiling_ft : float
        Altitude band [ft] (``-inf``/``inf`` for none).
    name : str
    """

    kind: str
    vertices: tuple[tuple[float, float], ...]
    floor_ft: float = -math.inf
    ceiling_ft: float = math.inf
    name: str = "zone"

    def __post_init__(self) -> None:
        if self.kind not in ("keep_in", "keep_out"):
            raise ConfigurationError(f"zone {self.name!r}: kind must be 'keep_in' or 'keep_out', got {self.kind!r}")
        v = np.asarray(self.vertices, float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise ConfigurationError(f"zone {self.name!r}: vertices must be at least 3 finite (north, east) pairs")
        if not self.floor_ft < self.ceiling_ft:
            raise ConfigurationError(f"zone {self.name!r}: floor_ft {self.floor_ft} must be below ceiling_ft "
                                     f"{self.ceiling_ft}")
        # signed area in (east, north) axes: positive = counter-clockwise seen from above with east right
        x, y = v[:, 1], v[:, 0]
        area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if abs(area) < 1.0:
            raise ConfigurationError(f"zone {self.name!r}: the polygon has no area")
        if area < 0:
            v = v[::-1]
        n = v.shape[0]
        for i in range(n):
            a, b, c = v[i], v[(i + 1) % n], v[(i + 2) % n]
            cross = (b[1] - a[1]) * (c[0] - b[0]) - (b[0] - a[0]) * (c[1] - b[1])
            if cross < -1e-9 * max(1.0, float(np.max(np.abs(v)))) ** 2:
                raise ConfigurationError(f"zone {self.name!r}: the polygon is not convex at vertex {i + 1} "
                                         f"(a non-convex area is several convex zones)")
        object.__setattr__(self, "vertices", tuple((float(p[0]), float(p[1])) for p in v))

    def edges(self) -> list[tuple[float, float, float]]:
        """Per edge ``(n_north, n_east, offset)``: ``d = n . p + offset`` [m], positive inside."""
        v = self.vertices
        out = []
        for i in range(len(v)):
            (n0, e0), (n1, e1) = v[i], v[(i + 1) % len(v)]
            dn, de = n1 - n0, e1 - e0
            L = math.hypot(dn, de)
            # counter-clockwise in (east, north): the interior is on the left of the edge direction
            nn, ne = de / L, -dn / L
            out.append((nn, ne, -(nn * n0 + ne * e0)))
        return out


@dataclass(frozen=True)
class Fence:
    """Keep-in and keep-out zones composed by smooth extrema (module docstring).

    Parameters
    ----------
    zones : sequence of Zone
    kappa : float
        Sharpness of the smooth extrema [1/ft].
    margin_ft : float
        Distance kept from the fence [ft] (subtracted from the composed barrier).
    band_scale : float
        Weight of the altitude-band terms in the composed barrier (> 0; the set where each term is >= 0 is
        unchanged).  A fixed-wing aircraft needs far more room to turn away from a wall than to level off under
        a ceiling, and the filter blends on one scale of predicted clearance [ft]: with ``band_scale = 3`` a 1000 ft
        vertical clearance counts as 3000 ft, so that the blending ramp suits both.
    """

    zones: tuple[Zone, ...]
    kappa: float = 0.02
    margin_ft: float = 0.0
    band_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.zones:
            raise ConfigurationError("fence: at least one zone is needed")
        if not self.kappa > 0:
            raise ConfigurationError(f"fence: kappa must be positive, got {self.kappa}")
        if not self.band_scale > 0:
            raise ConfigurationError(f"fence: band_scale must be positive, got {self.band_scale}")
        object.__setattr__(self, "zones", tuple(self.zones))

    def zone_values(self, z: Zone, north: float, east: float, h: float, radius: float = 0.0) -> list[float]:
        """The half-plane and band distances of zone ``z``, positive on the safe side (module docstring).

        Parameters
        ----------
        z : Zone
            The zone.
        north, east : float
            Position [m].
        h : float
            Altitude [ft].
        radius : float
            Radius of an orbit around ``(north, east)`` [ft], taken from every edge distance (0: a point).

        Returns
        -------
        list of float
            One distance per edge, then the floor and the ceiling terms when finite (scaled by ``band_scale``)
            [ft].
        """
        d = [(nn * north + ne * east + off) / FT for nn, ne, off in z.edges()]
        w = self.band_scale
        if z.kind == "keep_in":
            vals = [x - radius for x in d]
            if math.isfinite(z.floor_ft):
                vals.append(w * (h - z.floor_ft))
            if math.isfinite(z.ceiling_ft):
                vals.append(w * (z.ceiling_ft - h))
        else:
            vals = [-x - radius for x in d]
            if math.isfinite(z.floor_ft):
                vals.append(w * (z.floor_ft - h))
            if math.isfinite(z.ceiling_ft):
                vals.append(w * (h - z.ceiling_ft))
        return vals

    def margin(self, north: float, east: float, h: float, radius: float = 0.0) -> float:
        """The composed (smooth) barrier of the fence, less ``margin_ft``: >= 0 on the safe side.

        Parameters
        ----------
        north, east : float
            Position [m].
        h : float
            Altitude [ft].
        radius : float
            Radius of an orbit around ``(north, east)`` [ft] (0: a point; module docstring).

        Returns
        -------
        float
            Barrier value [ft].
        """
        k = self.kappa
        per = [smooth_min(v, k) if z.kind == "keep_in" else smooth_max(v, k)
               for z in self.zones for v in (self.zone_values(z, north, east, h, radius),)]
        return smooth_min(per, k) - self.margin_ft

    def distance(self, north: float, east: float, h: float | None) -> float:
        """Clearance from the fence, not smoothed: the minimum over the zones of the zone's clearance.

        A zone's clearance is made of its half-plane distances and, unless ``h`` is None, its altitude bands
        (not scaled by ``band_scale``).  Exact inside a keep-in polygon, a lower bound of the distance outside a
        keep-out polygon near its corners.

        Parameters
        ----------
        north, east : float
            Position [m].
        h : float or None
            Altitude [ft]; None leaves the bands out (horizontal clearance only).

        Returns
        -------
        float
            Clearance [ft], negative inside a forbidden volume.
        """
        out = math.inf
        for z in self.zones:
            d = [(nn * north + ne * east + off) / FT for nn, ne, off in z.edges()]
            band = [] if h is None else ([h - z.floor_ft, z.ceiling_ft - h] if z.kind == "keep_in"
                                         else [z.floor_ft - h, h - z.ceiling_ft])
            v = min(d + band) if z.kind == "keep_in" else max([-x for x in d] + band)
            out = min(out, v)
        return out

    def c_tables(self) -> tuple[str, int, int]:
        """C arrays of the zones: ``tbr_fz`` per zone (kind, first edge, edges, floor, ceiling) and ``tbr_fe``
        per edge (n_north, n_east, offset [m]); returns ``(source, n_zones, n_edges)``."""
        zrows, erows = [], []
        for z in self.zones:
            e = z.edges()
            zrows.append((1.0 if z.kind == "keep_in" else -1.0, float(len(erows)), float(len(e)),
                          z.floor_ft, z.ceiling_ft))
            erows += e

        def lit(v):
            return "INFINITY" if v == math.inf else ("-INFINITY" if v == -math.inf else repr(float(v)))
        src = (f"static const double tbr_fz[{5 * len(zrows)}] = {{" + ", ".join(lit(v) for r in zrows for v in r)
               + "};\n" + f"static const double tbr_fe[{3 * len(erows)}] = {{"
               + ", ".join(lit(v) for r in erows for v in r) + "};\n")
        return src, len(zrows), len(erows)
