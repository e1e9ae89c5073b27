"""Digital elevation grids: the terrain a ground-collision filter samples and JSBSim flies over.

A terrain is an :class:`ElevationGrid`: elevations [ft] on a regular grid of
north and east positions [m] (``values[i, j]`` at north ``north0 + i step``,
east ``east0 + j step``), read by bilinear interpolation and held flat beyond
its edges.  The same grid feeds JSBSim (``position/terrain-elevation-asl-ft``,
through :class:`testbed.rta.blocks.DEMTerrainBlock`) and the filter's
prediction (compiled into its C step as a table), so the filter samples
exactly the terrain the aircraft meets, at the points of its predicted path.

Generated terrains (:data:`TERRAINS`, :func:`make_terrain`), north is the
direction of flight of the shipped encounters:

* ``flat``: constant elevation;
* ``ridge``: a ridge across the track (a raised-cosine profile in the north
  direction, constant along east), rising from ``base`` to ``base + height``;
* ``box_canyon``: a valley along north between walls of height ``height``,
  ``width`` wide at the floor, closed by a wall at ``length`` (a dead end: an
  aircraft flying up the canyon below the rim must climb or turn at the end,
  and the walls limit the turn);
* ``sloping_valley``: a valley along north whose floor rises at
  ``slope_deg`` from ``start`` (walls of height ``height`` on both sides);
* ``rolling``: smooth hills (a sum of raised-cosine bumps at positions drawn
  from ``seed``), for normal low-level operations.

Positions come from JSBSim's geodetic latitude and longitude by a flat-earth
map around the origin (:func:`lat_lon_to_north_east`): metres per radian of
the WGS84 meridional and prime-vertical radii at the reference latitude.  The
grid and the filter use the same map, so they agree exactly; its error against
the ellipsoid over 50 km near the equator is below 0.1 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from testbed.core.errors import ConfigurationError

__all__ = ["TERRAINS", "ElevationGrid", "lat_lon_to_north_east", "make_terrain", "north_east_to_lat_lon"]

#: WGS84 semi-major axis [m] and first eccentricity squared
_A = 6378137.0
_E2 = 6.69437999014e-3
FT = 0.3048


def _radii(lat0_deg: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat0_deg))
    w = math.sqrt(1.0 - _E2 * s * s)
    return _A * (1.0 - _E2) / w ** 3, _A / w  # meridional, prime vertical


def lat_lon_to_north_east(lat_deg, lon_deg, lat0_deg: float = 0.0, lon0_deg: float = 0.0):
    """North and east [m] of a geodetic position (flat earth around ``(lat0, lon0)``; module docstring).

    Parameters
    ----------
    lat_deg, lon_deg : float or array_like
        Geodetic latitude and longitude [deg] (arrays broadcast).
    lat0_deg, lon0_deg : float
        Origin of the map [deg].

    Returns
    -------
    north, east : float or numpy.ndarray
        Position relative to the origin [m], shaped like the broadcast inputs.
    """
    rm, rn = _radii(lat0_deg)
    k = math.pi / 180.0
    return ((np.asarray(lat_deg, float) - lat0_deg) * k * rm,
            (np.asarray(lon_deg, float) - lon0_deg) * k * rn * math.cos(math.radians(lat0_deg)))


def north_east_to_lat_lon(north_m, east_m, lat0_deg: float = 0.0, lon0_deg: float = 0.0):
    """Inverse of :func:`lat_lon_to_north_east` (for JSBSim's ``ic/lat-geod-deg``, ``ic/long-gc-deg``).

    Parameters
    ----------
    north_m, east_m : float or array_like
        Position relative to the origin [m] (arrays broadcast).
    lat0_deg, lon0_deg : float
        Origin of the map [deg].

    Returns
    -------
    lat, lon : float or numpy.ndarray
        Geodetic latitude and longitude [deg], shaped like the broadcast inputs.
    """
    rm, rn = _radii(lat0_deg)
    k = 180.0 / math.pi
    return (lat0_deg + np.asarray(north_m, float) / rm * k,
            lon0_deg + np.asarray(east_m, float) / (rn * math.cos(math.radians(lat0_deg))) * k)


def map_constants(lat0_deg: float = 0.0, lon0_deg: float = 0.0) -> tuple[float, float, float, float]:
    """The constants of the flat-earth map around ``(lat0, lon0)`` (for the filters' C code).

    Parameters
    ----------
    lat0_deg, lon0_deg : float
        Origin of the map [deg].

    Returns
    -------
    tuple of float
        ``(lat0 [deg], lon0 [deg], m per deg of latitude, m per deg of longitude)``.
    """
    rm, rn = _radii(lat0_deg)
    k = math.pi / 180.0
    return lat0_deg, lon0_deg, k * rm, k * rn * math.cos(math.radians(lat0_deg))


@dataclass(frozen=True, eq=False)
class ElevationGrid:
    """Terrain elevation [ft] on a regular north-east grid [m] (module docstring).

    Parameters
    ----------
    north0, east0 : float
        Position of ``values[0, 0]`` [m].
    step : float
        Grid spacing in both directions [m].
    values : ndarray, shape (n_north, n_east)
        Elevations [ft], at least 2 x 2.
    name : str
        What it is (reports, the FMU's description).
    params : dict
        The generator parameters it was made with (:func:`make_terrain`; empty for a grid given as values).
    """

    north0: float
    east0: float
    step: float
    values: np.ndarray
    name: str = "terrain"
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(np.asarray(self.values, float))
        if v.ndim != 2 or v.shape[0] < 2 or v.shape[1] < 2:
            raise ConfigurationError(f"terrain {self.name!r}: values must be a 2-D grid of at least 2 x 2, got "
                                     f"shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ConfigurationError(f"terrain {self.name!r}: elevations must be finite")
        if not (self.step > 0 and math.isfinite(self.step)):
            raise ConfigurationError(f"terrain {self.name!r}: step must be positive, got {self.step}")
        object.__setattr__(self, "values", v)

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_north, n_east)``: the number of grid points along north and east."""
        return self.values.shape

    def elevation(self, north, east):
        """Bilinear elevation [ft] at ``(north, east)`` [m], held flat beyond the edges.

        Parameters
        ----------
        north, east : float or array_like
            Position [m] (arrays broadcast).

        Returns
        -------
        numpy.ndarray
            Elevation [ft], shaped like the broadcast inputs.
        """
        v = self.values
        ni, nj = v.shape
        fi = np.clip((np.asarray(north, float) - self.north0) / self.step, 0.0, ni - 1.0)
        fj = np.clip((np.asarray(east, float) - self.east0) / self.step, 0.0, nj - 1.0)
        i = np.minimum(np.floor(fi).astype(int), ni - 2)
        j = np.minimum(np.floor(fj).astype(int), nj - 2)
        a, b = fi - i, fj - j
        return ((1 - a) * ((1 - b) * v[i, j] + b * v[i, j + 1]) + a * ((1 - b) * v[i + 1, j] + b * v[i + 1, j + 1]))

    def __call__(self, north, east):
        return self.elevation(north, east)

    def scalar(self, north: float, east: float) -> float:
        """:meth:`elevation` of one point, in plain floats (the per-step path of the Python blocks).

        Parameters
        ----------
        north, east : float
            Position [m].

        Returns
        -------
        float
            Elevation [ft].
        """
        v = self.values
        ni, nj = v.shape
        fi = min(max((north - self.north0) / self.step, 0.0), ni - 1.0)
        fj = min(max((east - self.east0) / self.step, 0.0), nj - 1.0)
        i = min(int(fi), ni - 2)
        j = min(int(fj), nj - 2)
        a, b = fi - i, fj - j
        r0, r1 = v[i], v[i + 1]
        return (1 - a) * ((1 - b) * r0[j] + b * r0[j + 1]) + a * ((1 - b) * r1[j] + b * r1[j + 1])

    def c_table(self, prefix: str = "tbr_dem") -> str:
        """The grid as C: ``#define``s of its geometry and a ``static const double`` table (row-major).

        Parameters
        ----------
        prefix : str
            Name of the table; the macros are ``<PREFIX>_NI``, ``_NJ`` (grid size), ``_N0``, ``_E0`` (origin [m])
            and ``_STEP`` (spacing [m]).

        Returns
        -------
        str
            C source; the table holds the elevations [ft].
        """
        ni, nj = self.values.shape
        body = ",\n".join(", ".join(repr(float(x)) for x in row) for row in self.values)
        return (f"#define {prefix.upper()}_NI {ni}\n#define {prefix.upper()}_NJ {nj}\n"
                f"#define {prefix.upper()}_N0 {float(self.north0)!r}\n#define {prefix.upper()}_E0 "
                f"{float(self.east0)!r}\n#define {prefix.upper()}_STEP {float(self.step)!r}\n"
                f"static const double {prefix}[{ni * nj}] = {{\n{body}\n}};\n")

    def describe(self) -> str:
        """One line for reports: name, grid size, spacing and extent [m], elevation range [ft].

        Returns
        -------
        str
        """
        ni, nj = self.values.shape
        return (f"{self.name}: {ni} x {nj} grid, {self.step:g} m spacing, north {self.north0:g}..."
                f"{self.north0 + (ni - 1) * self.step:g} m, east {self.east0:g}...{self.east0 + (nj - 1) * self.step:g}"
                f" m, elevation {self.values.min():.0f}...{self.values.max():.0f} ft")


def _raised(x, x0: float, x1: float):
    """0 before ``x0``, 1 after ``x1``, a raised cosine in between (C1)."""
    s = np.clip((np.asarray(x, float) - x0) / (x1 - x0), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def _axes(north: tuple[float, float], east: tuple[float, float], step: float):
    n = np.arange(north[0], north[1] + 0.5 * step, step)
    e = np.arange(east[0], east[1] + 0.5 * step, step)
    return n, e, *np.meshgrid(n, e, indexing="ij")


def _flat(N, E, base=0.0):
    return np.full(N.shape, float(base))


def _ridge(N, E, base=0.0, height=3000.0, start=6000.0, rise=4000.0, top=1500.0):
    """Rises over ``rise`` m from ``start``, a plateau of ``top`` m, falls over ``rise`` m."""
    up = _raised(N, start, start + rise)
    down = _raised(N, start + rise + top, start + 2 * rise + top)
    return base + height * (up - down)


def _box_canyon(N, E, base=0.0, height=4000.0, width=2500.0, wall=1500.0, length=14000.0, end_rise=1200.0):
    """Floor ``width`` m wide along north at ``east = 0``, walls rising over ``wall`` m, closed at ``length``."""
    side = _raised(np.abs(E), 0.5 * width, 0.5 * width + wall)
    end = _raised(N, length, length + end_rise)
    return base + height * np.maximum(side, end)


def _sloping_valley(N, E, base=0.0, height=3000.0, width=3000.0, wall=2000.0, start=4000.0, slope_deg=4.0):
    """Floor rising at ``slope_deg`` from ``start`` (capped at the rim), walls on both sides."""
    k = math.tan(math.radians(slope_deg)) / FT  # ft per m
    floor = base + np.clip((N - start) * k, 0.0, height)
    side = _raised(np.abs(E), 0.5 * width, 0.5 * width + wall)
    return floor + (base + height - floor) * side


def _rolling(N, E, base=0.0, height=1200.0, radius=2500.0, count=40, seed=0):
    """``count`` raised-cosine hills of up to ``height`` ft and ``radius`` m, centres drawn from ``seed`` over the
    grid."""
    rng = np.random.default_rng(int(seed))
    z = np.full(N.shape, float(base))
    for _ in range(int(count)):
        n0, e0 = rng.uniform(float(N.min()), float(N.max())), rng.uniform(float(E.min()), float(E.max()))
        hgt, r = height * rng.uniform(0.3, 1.0), radius * rng.uniform(0.6, 1.4)
        d = np.hypot(N - n0, E - e0)
        z += hgt * (0.5 + 0.5 * np.cos(np.pi * np.clip(d / r, 0.0, 1.0)))
    return z


#: generator functions by name (keyword parameters in their signatures)
TERRAINS = {"flat": _flat, "ridge": _ridge, "box_canyon": _box_canyon, "sloping_valley": _sloping_valley,
            "rolling": _rolling}


def make_terrain(kind: str, *, north: tuple[float, float] = (-5000.0, 40000.0),
                 east: tuple[float, float] = (-15000.0, 15000.0), step: float = 250.0, **params) -> ElevationGrid:
    """Generate a terrain grid.

    Parameters
    ----------
    kind : str
        One of :data:`TERRAINS`.
    north, east : (float, float)
        Extent of the grid [m].
    step : float
        Grid spacing [m].
    **params
        Parameters of the generator (elevations and heights in ft, distances in m, angles in deg).

    Raises
    ------
    ConfigurationError
        On an unknown kind or parameter.
    """
    import inspect

    if kind not in TERRAINS:
        raise ConfigurationError(f"terrain kind {kind!r} is not one of {sorted(TERRAINS)}")
    fn = TERRAINS[kind]
    allowed = [p for p in inspect.signature(fn).parameters if p not in ("N", "E")]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ConfigurationError(f"terrain {kind!r}: unknown parameters {unknown}; allowed are {allowed}")
    if not (step > 0) or north[1] <= north[0] or east[1] <= east[0]:
        raise ConfigurationError(f"terrain {kind!r}: need step > 0 and increasing extents, got north {north}, "
                                 f"east {east}, step {step}")
    _, _, N, E = _axes(north, east, step)
    return ElevationGrid(float(north[0]), float(east[0]), float(step), fn(N, E, **params), name=kind,
                         params=dict(params))
