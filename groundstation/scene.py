"""The viser 3D view: ground plane, each vehicle's pose and trajectory, obstacle sectors as
wedges scaled and coloured by probability, heatmap textures, and (from a simulator) the true
pose and the scene's obstacles.

World frame is local NED (viser's up direction is set to -z); sector wedges and heatmaps are
children of the vehicle's body (FRD) frame, azimuth positive to the right (architecture.md 4.2).
Updates come through a worker thread and are rate-limited per node (viser coalesces anything
faster than ~60 Hz anyway), so the server loop never waits on viser or image encoding.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
from matplotlib import colormaps

from onboard_agent.background import Worker
from onboard_agent.heatmap_frame import Heatmap, HeatmapKind
from onboard_agent.protocol import Obstacles, Pose, Scene, Telemetry
from onboard_agent.sectors import SECTORS_DEG

WEDGE_MIN_M, WEDGE_MAX_M = 0.15, 1.5
TRAIL_POINTS = 600
POSE_PERIOD_S, TRAIL_PERIOD_S, IMAGE_PERIOD_S = 1 / 30, 1 / 5, 1 / 10
LUT = (np.asarray(colormaps["viridis"](np.linspace(0, 1, 256)))[:, :3] * 255).astype(np.uint8)
"""Viridis, uint8 (256, 3): heatmap pixel value -> RGB."""


def wedge_mesh(lo_deg: float, hi_deg: float, steps: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A flat unit-radius fan in the body x-y plane from azimuth lo to hi (deg, + right)."""
    angles = np.radians(np.linspace(lo_deg, hi_deg, steps + 1))
    verts = np.zeros((steps + 2, 3), np.float32)
    verts[1:, 0], verts[1:, 1] = np.cos(angles), np.sin(angles)
    faces = np.array([[0, i, i + 1] for i in range(1, steps + 1)], np.uint32)
    return verts, faces


def probability_color(p: float) -> tuple[int, int, int]:
    """Green (clear) through yellow to red (obstacle)."""
    p = min(1.0, max(0.0, p))
    return (int(255 * min(1.0, 2 * p)), int(255 * min(1.0, 2 * (1 - p))), 40)


@dataclass
class _Nodes:
    body: Any
    wedges: dict[str, Any]
    trail: Any = None
    truth: Any = None
    truth_trail: Any = None
    images: dict[HeatmapKind, Any] = field(default_factory=dict)
    points: dict[str, deque[tuple[float, float, float]]] = field(default_factory=dict)
    last: dict[str, float] = field(default_factory=dict)

    def due(self, key: str, period_s: float) -> bool:
        now = time.monotonic()
        if now - self.last.get(key, -math.inf) < period_s:
            return False
        self.last[key] = now
        return True


class SceneView:
    """A viser server on ``host:port`` (port 0 = any free port) showing every vehicle."""

    def __init__(self, host: str, port: int) -> None:
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(show_share_button=False)
        scene = self.server.scene
        scene.set_up_direction("-z")
        scene.add_grid("/ground", width=20.0, height=20.0, plane="xy", cell_size=1.0)
        self._nodes: dict[str, _Nodes] = {}
        self._worker: Worker[tuple[str, Pose | Obstacles | Scene | Heatmap]] = Worker(
            "viser-scene", self._handle, maxlen=256
        )

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def vehicles(self) -> list[str]:
        return sorted(self._nodes)

    def offer(self, vehicle_id: str, item: Telemetry | Heatmap) -> None:
        """Show ``item`` if the 3D view draws it; never blocks."""
        if isinstance(item, Pose | Obstacles | Scene | Heatmap):
            self._worker.offer((vehicle_id, item))

    def drain(self) -> bool:
        return self._worker.drain()

    def wedge_scale(self, vehicle_id: str, sector: str) -> float:
        """Current radius (m) of a sector wedge, for tests."""
        return float(np.asarray(self._nodes[vehicle_id].wedges[sector].scale).ravel()[0])

    def close(self) -> None:
        self._worker.close()
        self.server.stop()

    # ---- worker thread ------------------------------------------------------------------
    def _vehicle(self, vid: str) -> _Nodes:
        nodes = self._nodes.get(vid)
        if nodes is None:
            scene = self.server.scene
            body = scene.add_frame(f"/vehicles/{vid}", axes_length=0.3, axes_radius=0.02)
            scene.add_label(f"/vehicles/{vid}/label", vid, position=(0.0, 0.0, -0.3))
            wedges = {}
            for name, (lo, hi) in SECTORS_DEG.items():
                verts, faces = wedge_mesh(lo, hi)
                wedges[name] = scene.add_mesh_simple(
                    f"/vehicles/{vid}/sectors/{name}",
                    verts,
                    faces,
                    color=probability_color(0.0),
                    opacity=0.6,
                    side="double",
                    scale=WEDGE_MIN_M,
                )
            nodes = self._nodes[vid] = _Nodes(body=body, wedges=wedges)
        return nodes

    def _handle(self, item: tuple[str, Pose | Obstacles | Scene | Heatmap]) -> None:
        vid, msg = item
        nodes = self._vehicle(vid)
        if isinstance(msg, Pose):
            self._pose(vid, nodes, msg)
        elif isinstance(msg, Obstacles):
            for name in SECTORS_DEG:
                p = float(getattr(msg, f"p_{name}"))
                wedge = nodes.wedges[name]
                wedge.scale = WEDGE_MIN_M + (WEDGE_MAX_M - WEDGE_MIN_M) * p
                wedge.color = probability_color(p)
        elif isinstance(msg, Scene):
            self._scene(msg)
        elif nodes.due(f"image{int(msg.kind)}", IMAGE_PERIOD_S):
            self._image(vid, nodes, msg)

    def _pose(self, vid: str, nodes: _Nodes, msg: Pose) -> None:
        trail = nodes.points.setdefault(msg.source, deque(maxlen=TRAIL_POINTS))
        trail.append(msg.position)
        scene = self.server.scene
        if msg.source == "truth" and nodes.truth is None:
            nodes.truth = scene.add_frame(f"/truth/{vid}", axes_length=0.2, axes_radius=0.01)
        target = nodes.truth if msg.source == "truth" else nodes.body
        if nodes.due(f"pose:{msg.source}", POSE_PERIOD_S):
            target.position, target.wxyz = msg.position, msg.q_wxyz
        if len(trail) >= 2 and nodes.due(f"trail:{msg.source}", TRAIL_PERIOD_S):
            pts = np.asarray(trail, np.float32)
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            attr = "truth_trail" if msg.source == "truth" else "trail"
            handle = getattr(nodes, attr)
            if handle is None:
                color = (255, 160, 0) if msg.source == "truth" else (60, 160, 255)
                path = f"/trails/{vid}/{msg.source}"
                setattr(
                    nodes, attr, scene.add_line_segments(path, segs, colors=color, thickness=0.02)
                )
            else:
                handle.points = segs

    def _scene(self, msg: Scene) -> None:
        scene = self.server.scene
        scene.remove_by_name("/scene")
        for i, ob in enumerate(msg.obstacles):
            name = f"/scene/obstacle_{i}"
            if ob.shape == "box":
                scene.add_box(
                    name, color=(200, 80, 80), dimensions=ob.size, position=ob.center, opacity=0.7
                )
            else:
                scene.add_cylinder(
                    name,
                    radius=ob.size[0] / 2,
                    height=ob.size[2],
                    color=(200, 80, 80),
                    position=ob.center,
                    opacity=0.7,
                )

    def _image(self, vid: str, nodes: _Nodes, msg: Heatmap) -> None:
        rgb = LUT[msg.pixels]
        handle = nodes.images.get(msg.kind)
        if handle is not None:
            handle.image = rgb
            return
        offsets = {
            HeatmapKind.DOWN_X: (0.0, -0.5, -0.6),
            HeatmapKind.DOWN_Y: (0.0, 0.5, -0.6),
            HeatmapKind.FRONT: (0.8, 0.0, -0.6),
        }
        nodes.images[msg.kind] = self.server.scene.add_image(
            f"/vehicles/{vid}/heatmaps/{msg.kind.name.lower()}",
            rgb,
            render_width=0.5,
            render_height=0.5,
            position=offsets[msg.kind],
            format="jpeg",
        )
