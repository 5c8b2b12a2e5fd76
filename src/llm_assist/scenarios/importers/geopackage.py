"""GeoPackage geometry blobs and the UTM projection, with sqlite3 + shapely only (no GDAL/pyproj).

* A GeoPackage geometry blob is ``GP`` + version + flags + int32 srs_id + an optional envelope
  (0, 4, 6 or 8 doubles, by the flags' envelope code) + standard WKB.
* UTM is transverse Mercator on WGS84 with Krueger's series to third order in n (mm-level inside
  a zone): see ``nuplan_data.md`` section 4.1 for the formulas.
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

FloatArray = npt.NDArray[np.float64]

WGS84_A_M = 6_378_137.0
WGS84_F = 1.0 / 298.257223563
UTM_K0 = 0.9996
UTM_FALSE_EASTING_M = 500_000.0
UTM_FALSE_NORTHING_SOUTH_M = 10_000_000.0

_ENVELOPE_DOUBLES = {0: 0, 1: 4, 2: 6, 3: 6, 4: 8}


class GeoPackageError(ValueError):
    """A malformed GeoPackage (blob, table or spatial reference)."""


def decode_geometry(blob: bytes | memoryview | None) -> shapely.Geometry | None:
    """A shapely geometry from one GeoPackage binary blob (None for NULL or empty geometries).

    Raises:
        GeoPackageError: not a GeoPackage blob, or its WKB is malformed.
    """
    if blob is None:
        return None
    data = bytes(blob)
    if len(data) < 8 or data[:2] != b"GP":
        raise GeoPackageError("geometry blob does not start with the 'GP' magic")
    flags = data[3]
    if flags & 0b0010_0000:
        raise GeoPackageError("extended GeoPackage geometry types are not supported")
    envelope = (flags >> 1) & 0b111
    if envelope not in _ENVELOPE_DOUBLES:
        raise GeoPackageError(f"invalid envelope code {envelope}")
    if flags & 0b0001_0000:
        return None
    start = 8 + 8 * _ENVELOPE_DOUBLES[envelope]
    try:
        return shapely.from_wkb(data[start:])
    except shapely.errors.GEOSException as exc:
        raise GeoPackageError(f"malformed WKB: {exc}") from None


def blob_srs_id(blob: bytes) -> int:
    """The srs_id stored in a GeoPackage blob header."""
    little = bool(blob[3] & 1)
    return int(struct.unpack("<i" if little else ">i", bytes(blob[4:8]))[0])


def encode_geometry(geom: shapely.Geometry, srs_id: int) -> bytes:
    """A GeoPackage blob (little endian, no envelope) for a geometry (used to write test maps)."""
    return b"GP" + bytes([0, 0b0000_0001]) + struct.pack("<i", srs_id) + shapely.to_wkb(
        geom, byte_order=1
    )


# ------------------------------------------------------------------------------- projections
@dataclass(frozen=True, slots=True)
class UtmZone:
    """A UTM zone: number 1-60 and hemisphere."""

    number: int
    north: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.number <= 60:
            raise ValueError(f"UTM zone must be 1..60, got {self.number}")

    @property
    def central_meridian_deg(self) -> float:
        """Central meridian [deg] (zone 11 -> -117)."""
        return -183.0 + 6.0 * self.number

    @property
    def epsg(self) -> int:
        """The EPSG code (WGS84 / UTM)."""
        return (32600 if self.north else 32700) + self.number

    @staticmethod
    def from_epsg(code: int | str) -> UtmZone:
        """Parse ``32611``, ``"EPSG:32611"`` or ``"epsg:32611"``.

        Raises:
            GeoPackageError: not a WGS84 / UTM code.
        """
        text = str(code).strip().lower().removeprefix("epsg:")
        try:
            value = int(text)
        except ValueError:
            raise GeoPackageError(f"not an EPSG code: {code!r}") from None
        if 32601 <= value <= 32660:
            return UtmZone(value - 32600, True)
        if 32701 <= value <= 32760:
            return UtmZone(value - 32700, False)
        raise GeoPackageError(f"EPSG:{value} is not a WGS84 / UTM zone")


def _series() -> tuple[float, float, tuple[float, float, float]]:
    n = WGS84_F / (2.0 - WGS84_F)
    big_a = WGS84_A_M / (1.0 + n) * (1.0 + n**2 / 4.0 + n**4 / 64.0)
    alpha = (n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16, 13 * n**2 / 48 - 3 * n**3 / 5, 61 * n**3 / 240)
    return n, big_a, alpha


def lonlat_to_utm(lon_deg: npt.ArrayLike, lat_deg: npt.ArrayLike, zone: UtmZone
                  ) -> tuple[FloatArray, FloatArray]:
    """Easting and northing [m] of WGS84 longitudes / latitudes [deg] in a UTM zone."""
    n, big_a, alpha = _series()
    lam = np.deg2rad(np.asarray(lon_deg, dtype=np.float64) - zone.central_meridian_deg)
    phi = np.deg2rad(np.asarray(lat_deg, dtype=np.float64))
    e = 2.0 * np.sqrt(n) / (1.0 + n)
    sin_phi = np.sin(phi)
    t = np.sinh(np.arctanh(sin_phi) - e * np.arctanh(e * sin_phi))
    xi = np.arctan2(t, np.cos(lam))
    eta = np.arctanh(np.sin(lam) / np.sqrt(1.0 + t * t))
    east = eta.copy()
    north = xi.copy()
    for j, a_j in enumerate(alpha, start=1):
        east += a_j * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
        north += a_j * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
    east = UTM_FALSE_EASTING_M + UTM_K0 * big_a * east
    north = UTM_K0 * big_a * north
    if not zone.north:
        north = north + UTM_FALSE_NORTHING_SOUTH_M
    return east, north


def project_geometries(geoms: Sequence[shapely.Geometry | None], zone: UtmZone
                       ) -> list[shapely.Geometry | None]:
    """Every vertex of lon/lat geometries projected to the UTM zone (one vectorised pass)."""
    arr = np.array(list(geoms), dtype=object)
    present = np.array([g is not None for g in arr], dtype=bool)
    if not present.any():
        return list(arr)

    def transform(coords: FloatArray) -> FloatArray:
        east, north = lonlat_to_utm(coords[:, 0], coords[:, 1], zone)
        return np.column_stack([east, north])

    arr[present] = shapely.transform(arr[present], transform)
    return list(arr)


# ------------------------------------------------------------------------------------- tables
def feature_tables(con: sqlite3.Connection) -> dict[str, tuple[str, int]]:
    """Feature table name -> (geometry column, srs_id), from ``gpkg_geometry_columns``."""
    try:
        rows = con.execute(
            "SELECT table_name, column_name, srs_id FROM gpkg_geometry_columns"
        ).fetchall()
    except sqlite3.DatabaseError as exc:
        raise GeoPackageError(f"not a GeoPackage (gpkg_geometry_columns: {exc})") from None
    return {str(t): (str(c), int(s)) for t, c, s in rows}


def srs_is_geographic(con: sqlite3.Connection, srs_id: int) -> bool:
    """True for lon/lat reference systems (EPSG:4326 and other GEOGCS definitions)."""
    if srs_id == 4326:
        return True
    try:
        row = con.execute(
            "SELECT definition FROM gpkg_spatial_ref_sys WHERE srs_id = ?", (srs_id,)
        ).fetchone()
    except sqlite3.DatabaseError:
        row = None
    if row is None or row[0] is None:
        return False
    text = str(row[0]).upper()
    return text.startswith("GEOGCS") or text.startswith("GEOGCRS")
