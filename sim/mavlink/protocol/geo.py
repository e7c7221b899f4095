"""Local NED <-> latitude/longitude around a home point.

The same flat-earth approximation ArduPilot uses (``Location::offset``): 1e-7 degree of
latitude is ``LATLON_TO_M`` metres, and a degree of longitude shrinks by cos(latitude).
Accurate to centimetres within the 5 km arena of §4.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LATLON_TO_M = 0.011131884502145034
"""Metres per 1e-7 degree of latitude (ArduPilot ``LOCATION_SCALING_FACTOR``)."""


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic point: WGS84 latitude and longitude in degrees, altitude AMSL in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0):
            raise ValueError(f"latitude must be in (-90, 90), got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"longitude must be in [-180, 180], got {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"altitude must be finite, got {self.alt_m}")

    @classmethod
    def parse(cls, text: str) -> GeoPoint:
        """``"LAT,LON[,ALT]"`` in degrees and metres."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError(f"expected LAT,LON[,ALT], got {text!r}")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise ValueError(f"expected numbers in LAT,LON[,ALT], got {text!r}") from None
        return cls(*values)


DEFAULT_HOME = GeoPoint(-35.363261, 149.165230, 584.0)
"""ArduPilot SITL's default home (CMAC, Canberra)."""


def _lon_scale(lat_deg: float) -> float:
    return max(math.cos(math.radians(lat_deg)), 0.01)


def ned_to_geo(north_m: float, east_m: float, down_m: float, home: GeoPoint) -> GeoPoint:
    """The geodetic point ``(north, east, down)`` metres from ``home``."""
    lat = home.lat_deg + north_m / LATLON_TO_M * 1e-7
    lon = home.lon_deg + east_m / (LATLON_TO_M * _lon_scale(home.lat_deg)) * 1e-7
    lon = (lon + 180.0) % 360.0 - 180.0
    return GeoPoint(lat, lon, home.alt_m - down_m)


def geo_to_ned(point: GeoPoint, home: GeoPoint) -> tuple[float, float, float]:
    """(north, east, down) metres of ``point`` from ``home``; inverse of :func:`ned_to_geo`."""
    dlon = (point.lon_deg - home.lon_deg + 180.0) % 360.0 - 180.0
    north = (point.lat_deg - home.lat_deg) * 1e7 * LATLON_TO_M
    east = dlon * 1e7 * LATLON_TO_M * _lon_scale(home.lat_deg)
    return north, east, home.alt_m - point.alt_m


def to_e7(deg: float) -> int:
    """Degrees to the int32 degE7 of MAVLink position messages."""
    return round(deg * 1e7)
