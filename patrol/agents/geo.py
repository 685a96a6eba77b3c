"""Local mission frame <-> WGS84, the way Paparazzi flight plans place waypoints.

Paparazzi's default waypoint frame (``wp_frame="UTM"``) puts a waypoint at ``x`` metres east and
``y`` metres north of the reference point ``lat0/lon0`` *in UTM coordinates of the reference's
zone*. We use the same frame everywhere (mission files, flight plans, simulator, bus messages), so a
position means the same thing to us and to a real ground station.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache, cached_property

from pyproj import Transformer


def utm_zone(lon: float) -> int:
    """The UTM zone (1..60) of a longitude in degrees."""
    return int((lon + 180.0) // 6.0) % 60 + 1


def _real(value: object) -> bool:
    """A finite number (a mission file may put anything there: a string is a bad value, not a crash)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class LocalFrame:
    """Metres east/north of a reference point, in the UTM zone of that point."""

    lat0: float
    lon0: float

    def __post_init__(self) -> None:
        if not (_real(self.lat0) and -80.0 <= self.lat0 <= 84.0):
            raise ValueError(f"lat0 must be a latitude within UTM's range [-80, 84], got {self.lat0}")
        if not (_real(self.lon0) and -180.0 <= self.lon0 <= 180.0):
            raise ValueError(f"lon0 must be a longitude in [-180, 180], got {self.lon0}")

    @cached_property
    def _epsg(self) -> str:
        return f"EPSG:{(32600 if self.lat0 >= 0 else 32700) + utm_zone(self.lon0)}"

    @cached_property
    def _to_utm(self) -> Transformer:
        return _transformer("EPSG:4326", self._epsg)

    @cached_property
    def _from_utm(self) -> Transformer:
        return _transformer(self._epsg, "EPSG:4326")

    @cached_property
    def origin_utm(self) -> tuple[float, float]:
        """UTM easting and northing (m) of the reference point."""
        return self._to_utm.transform(self.lon0, self.lat0)

    def to_xy(self, lat: float, lon: float) -> tuple[float, float]:
        """Metres east and north of the reference point."""
        east, north = self._to_utm.transform(lon, lat)
        e0, n0 = self.origin_utm
        return east - e0, north - n0

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        """Latitude and longitude (deg) of a point x m east, y m north of the reference."""
        e0, n0 = self.origin_utm
        lon, lat = self._from_utm.transform(e0 + x, n0 + y)
        return lat, lon


@cache
def _transformer(source: str, target: str) -> Transformer:
    """One transformer per pair of systems for the whole process: building one costs a third of a
    millisecond, more than the orders that need it."""
    return Transformer.from_crs(source, target, always_xy=True)
