"""Inverse sensor models: laser scans and depth to sensor grids, and grid values to masses."""

from evgrid.sensors.depth import depth_image_to_points, depth_image_to_scan, points_to_scan
from evgrid.sensors.laser import Scan, SilentBeams, dropout_limits, scan_to_grid, scan_to_points

# --- occupancy values / labels -> masses (evgrid.sensors.occupancy) ---
from evgrid.sensors.occupancy import (
    categorise_occupancy,
    labels_to_masses,
    occupancy_to_masses,
    occupied_subset,
)

# --- end occupancy ---

__all__ = [
    "Scan",
    "SilentBeams",
    "categorise_occupancy",
    "depth_image_to_points",
    "depth_image_to_scan",
    "dropout_limits",
    "labels_to_masses",
    "occupancy_to_masses",
    "occupied_subset",
    "points_to_scan",
    "scan_to_grid",
    "scan_to_points",
]
