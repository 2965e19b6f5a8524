"""What an autopilot's estimator reports of where the vehicle is: the local NED position from home, the geodetic
position, the heights and speeds that LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ALTITUDE and VFR_HUD carry. Pure.

The mock's estimator is perfect: it reports the plant's true ``Translation`` (``sitl_mock.plants``; the rig's fixed
point on the rigid body) from the moment the position estimate is valid (``mock.position_estimate_after_s``) on.

Home, where the vehicle booted, is the plant's (``Plant.home``, ``sitl_mock.plants.HOMES``: the SITLs' default
homes, PX4's 47.397742, 8.545594 at 488 m, ArduPilot's CMAC -35.363262, 149.165237 at 584 m). The SITLs' logs
show them within 1e-7 degree and 1 m: PX4 SIH reports 488.95 m resting, ArduPilot's HOME_POSITION is -35.3632621,
149.1652374 at 584.09 m.

Geodetic positions: PX4 with its azimuthal equidistant projection (``MapProjection::reproject``, radius 6371 km),
ArduPilot with its flat-earth offset (``Location::offset``, LOCATION_SCALING_FACTOR). Angles in radians, degrees
only in the names of the outputs that carry them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

#: PX4's CONSTANTS_RADIUS_OF_EARTH [m]
EARTH_RADIUS_PX4_M = 6371000.0
#: ArduPilot's LOCATION_SCALING_FACTOR: metres per 1e-7 degree of latitude [m]
LOCATION_SCALING_FACTOR = 0.011131884502145034


class Home(NamedTuple):
    """The home point (where the vehicle booted, on the ground): latitude, longitude [deg], ground AMSL [m]; a
    plant's ``home`` as ``Home(*plant.home)``."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def px4_reproject(home: Home, north_m: float, east_m: float) -> tuple[float, float]:
    """(lat, lon) [deg] of a point ``north_m``, ``east_m`` [m] from ``home``: PX4's ``MapProjection::reproject``
    (azimuthal equidistant)."""
    x, y = north_m / EARTH_RADIUS_PX4_M, east_m / EARTH_RADIUS_PX4_M
    c = math.hypot(x, y)
    if c == 0.0:
        return home.lat_deg, home.lon_deg
    lat0, lon0 = math.radians(home.lat_deg), math.radians(home.lon_deg)
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def ardupilot_offset(home: Home, north_m: float, east_m: float) -> tuple[float, float]:
    """(lat, lon) [deg] of a point ``north_m``, ``east_m`` [m] from ``home``: ArduPilot's ``Location::offset`` (in
    1e-7 degree integers, the longitude scaled by cos of the mid latitude, floored at 0.01)."""
    lat_e7 = round(home.lat_deg * 1e7)
    lon_e7 = round(home.lon_deg * 1e7)
    dlat = int(north_m / LOCATION_SCALING_FACTOR)
    scale = max(0.01, math.cos(math.radians((lat_e7 + dlat / 2) * 1e-7)))
    dlon = int(east_m / LOCATION_SCALING_FACTOR / scale)
    return (lat_e7 + dlat) * 1e-7, (lon_e7 + dlon) * 1e-7


class Navigation(NamedTuple):
    """The estimate the telemetry reports (SI, NED from home; ``valid``: a position estimate exists)."""

    valid: bool
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float  #: height above mean sea level [m]
    height_m: float  #: height above home, -D [m]
    heading_rad: float  #: yaw, wrapped to [0, 2 pi)
    groundspeed_m_s: float
    climb_m_s: float  #: -vD [m/s]


def navigation(
    flavor: str,
    valid: bool,
    position_ned_m: tuple[float, float, float],
    velocity_ned_m_s: tuple[float, float, float],
    yaw_rad: float,
    home: Home,
) -> Navigation:
    """The estimate of the true position and velocity (from ``Translation``), as ``flavor``'s estimator reports it.

    Without a position estimate (``valid`` False) the horizontal position is unknown (0, 0 from home, home's
    latitude and longitude are reported as the autopilots send them stale) while the height and climb rate (baro)
    stay known, as both estimators keep the vertical channel on the barometer."""
    n, e, d = (float(x) for x in position_ned_m)
    vn, ve, vd = (float(x) for x in velocity_ned_m_s)
    if not valid:
        n = e = vn = ve = 0.0
    project = px4_reproject if flavor == "px4" else ardupilot_offset
    lat, lon = project(home, n, e)
    return Navigation(
        valid,
        (n, e, d),
        (vn, ve, vd),
        lat,
        lon,
        home.alt_m - d,
        -d,
        math.fmod(math.fmod(yaw_rad, 2.0 * math.pi) + 2.0 * math.pi, 2.0 * math.pi),
        math.hypot(vn, ve),
        -vd,
    )
