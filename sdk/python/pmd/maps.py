"""Maps as numpy arrays (DESIGN.md "Maps", protocol/SPEC.md FetchMap).

A map is float32 on a uniform grid in the stage frame, millimetres: value
[j, i] is at x = x0 + i*dx, y = y0 + j*dy; row j = 0 is the smallest y;
NaN where there is no data.
"""

from dataclasses import dataclass

import grpc
import numpy as np

from pmd.errors import PmdError
from pmd.tiff import TiffError, read_float32_tiff


@dataclass(frozen=True)
class Grid:
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    @classmethod
    def from_proto(cls, g):
        return cls(g.x0_mm, g.y0_mm, g.dx_mm, g.dy_mm, int(g.nx), int(g.ny))

    @property
    def shape(self):
        """numpy's (rows, columns) = (ny, nx)."""
        return (self.ny, self.nx)

    def x(self):
        """The nodes' x, mm (nx values)."""
        return self.x0 + self.dx * np.arange(self.nx)

    def y(self):
        """The nodes' y, mm (ny values)."""
        return self.y0 + self.dy * np.arange(self.ny)


@dataclass
class Map:
    """One map of a result: `values` is float32 shaped (ny, nx), row 0 the
    smallest y."""
    name: str
    unit: str
    grid: Grid
    values: np.ndarray
    measurement_id: int = 0

    @classmethod
    def from_raw(cls, data, grid, unit="", name="", measurement_id=0):
        """From MAP_ENCODING_RAW_F32LE bytes: nx*ny little-endian float32, row 0 first."""
        want = grid.nx * grid.ny * 4
        if len(data) != want:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, name or "map",
                                       f"{len(data)} bytes of float32 for a {grid.nx} x {grid.ny} grid ({want})")
        values = np.frombuffer(bytes(data), dtype="<f4").astype(np.float32).reshape(grid.ny, grid.nx)
        return cls(name, unit, grid, values, measurement_id)

    @classmethod
    def from_tiff(cls, data, grid, unit="", name="", measurement_id=0):
        """From the stored float32 TIFF (MAP_ENCODING_TIFF)."""
        try:
            values = read_float32_tiff(data)
        except TiffError as e:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, name or "map", f"TIFF: {e}") from e
        if values.shape != grid.shape:
            raise PmdError.local_error(grpc.StatusCode.DATA_LOSS, name or "map",
                                       f"TIFF is {values.shape[1]} x {values.shape[0]}, the grid {grid.nx} x {grid.ny}")
        return cls(name, unit, grid, values, measurement_id)

    @property
    def shape(self):
        return self.values.shape

    def x(self):
        return self.grid.x()

    def y(self):
        return self.grid.y()

    def valid_fraction(self):
        """The share of nodes with data (not NaN)."""
        return float(np.count_nonzero(~np.isnan(self.values))) / max(self.values.size, 1)
