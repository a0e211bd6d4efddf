"""gridmerge's foundation layer: occupancy grids, ROS map I/O, preprocessing, geometry, scans.

It imports no other gridmerge layer.
"""

from mapping.errors import (
    ConfigError,
    GridmergeError,
    GridMismatchError,
    MapFormatError,
    MapValueError,
    OutputError,
    unknown_name,
)
from mapping.geometry import (
    downsample,
    resample,
    resample_onto,
    turn_about_centre,
    turned,
    union_canvas,
    warp_values,
)
from mapping.grid import (
    DEFAULT_MAX_CELLS,
    FREE_THRESH,
    LOGODDS_LIMIT,
    OCCUPIED_THRESH,
    GridSpec,
    OccupancyGrid,
    Pose2,
    wrap_angle,
)
from mapping.integrate import InverseSensorModel, integrate_scan, integrate_scan_into
from mapping.io import (
    MapWarning,
    atomic_write_bytes,
    check_writable_dir,
    load_map,
    read_image_map,
    read_map,
    write_map,
)
from mapping.preprocess import crop_unknown, normalize_shades

__all__ = [
    "DEFAULT_MAX_CELLS",
    "FREE_THRESH",
    "LOGODDS_LIMIT",
    "OCCUPIED_THRESH",
    "ConfigError",
    "GridMismatchError",
    "GridSpec",
    "GridmergeError",
    "InverseSensorModel",
    "MapFormatError",
    "MapValueError",
    "MapWarning",
    "OccupancyGrid",
    "OutputError",
    "Pose2",
    "atomic_write_bytes",
    "check_writable_dir",
    "crop_unknown",
    "downsample",
    "integrate_scan",
    "integrate_scan_into",
    "load_map",
    "normalize_shades",
    "read_image_map",
    "read_map",
    "resample",
    "resample_onto",
    "turn_about_centre",
    "turned",
    "union_canvas",
    "warp_values",
    "wrap_angle",
    "unknown_name",
    "write_map",
]
