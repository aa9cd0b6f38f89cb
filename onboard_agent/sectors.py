"""The forward radar's three obstacle sectors: the one table every user imports.

Azimuth in degrees, positive to the right (FRD body frame): left [-45, -15), center
[-15, 15], right (15, 45]. The DSP crops its Capon map by these columns, the simulator labels
its scenes by them, the collision model, the avoidance filter, the ground station's 3D wedges
and the browser's overlay (``web/js/sectors.js``, generated from this module by
``python -m groundstation.webgen``) all read them from here. No internal imports, so any
package, the ground station included, may import it.
"""

from __future__ import annotations

SECTOR_NAMES: tuple[str, str, str] = ("left", "center", "right")
"""Sector names, in the order of every per-sector tuple (probabilities, labels, returns)."""

SECTOR_EDGE_DEG = 15.0
"""|azimuth| <= this is the center sector, deg."""

SECTOR_LIMIT_DEG = 45.0
"""The outer edge of the side sectors, deg."""

SECTORS_DEG: dict[str, tuple[float, float]] = {
    "left": (-SECTOR_LIMIT_DEG, -SECTOR_EDGE_DEG),
    "center": (-SECTOR_EDGE_DEG, SECTOR_EDGE_DEG),
    "right": (SECTOR_EDGE_DEG, SECTOR_LIMIT_DEG),
}
"""Name -> (low, high) azimuth, deg, ascending; in :data:`SECTOR_NAMES` order."""

RETURNS_NEAR_M = 0.35
"""Returns nearer than this (m) are not used: there the airframe's own (8-25 cm, smeared by
the range window) are as strong as an obstacle's. The DSP drops them; the avoidance memory
leaves points this close to the live sectors."""
