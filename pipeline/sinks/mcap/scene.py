"""Foxglove ``SceneUpdate`` messages: the Earth, the track, the bodies, the released orbit.

Frame ``inertial`` (the paper's X-Y-Z), in scene units (:mod:`pipeline.sinks.scene`). Every
message is complete on its own, so seeking shows the latest state of each topic.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from ..scene import ORBITER, PAYLOAD, TETHER

FRAME_ID = "inertial"


def rgba(rgb: Sequence[int], alpha: float = 1.0) -> tuple[float, float, float, float]:
    """An RGB 0-255 colour as Foxglove's (r, g, b, a) in 0-1."""
    return (*(round(c / 255.0, 4) for c in rgb), alpha)


def vector(p: Sequence[float]) -> dict[str, float]:
    """A point in scene units, to 1e-6 (1 m)."""
    return {"x": round(float(p[0]), 6), "y": round(float(p[1]), 6), "z": round(float(p[2]), 6)}


def color(colour: Sequence[float]) -> dict[str, float]:
    return dict(zip("rgba", colour, strict=True))


IDENTITY_POSE = {
    "position": {"x": 0.0, "y": 0.0, "z": 0.0},
    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
}


def sphere(center: Sequence[float], diameter: float, colour: Sequence[float]) -> dict[str, Any]:
    pose = {**IDENTITY_POSE, "position": vector(center)}
    size = {"x": diameter, "y": diameter, "z": diameter}
    return {"pose": pose, "size": size, "color": color(colour)}


def line(points: Any, colour: Sequence[float], thickness_px: float) -> dict[str, Any]:
    """A line strip, ``thickness_px`` screen pixels wide."""
    return {
        "type": 0,  # LINE_STRIP
        "pose": IDENTITY_POSE,
        "thickness": thickness_px,
        "scale_invariant": True,
        "points": [vector(p) for p in points],
        "color": color(colour),
    }


def entity(
    time_ns: int,
    entity_id: str,
    spheres: Sequence[dict[str, Any]] = (),
    lines: Sequence[dict[str, Any]] = (),
) -> dict[str, Any]:
    return {
        "timestamp": {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000},
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced
        "frame_locked": False,
        "spheres": list(spheres),
        "lines": list(lines),
    }


def scene_update(*entities: dict[str, Any]) -> dict[str, Any]:
    return {"deletions": [], "entities": list(entities)}


def bodies_template(body: float) -> str:
    """The JSON of a ``/scene/bodies`` message with %-slots for its time and coordinates.

    Built once per run from the same dicts as the other scene messages (so the structure
    cannot drift), then filled per frame: ``json.dumps`` of ~200 nested dicts per run was most
    of the sink's time.
    """
    zero = (0.0, 0.0, 0.0)
    message = scene_update(
        entity(0, "orbiter", spheres=[sphere(zero, body, rgba(ORBITER))]),
        entity(0, "payload", spheres=[sphere(zero, body, rgba(PAYLOAD))]),
        entity(0, "tether", lines=[line([zero, zero], rgba(TETHER), 2.0)]),
    )

    def slot(k: int) -> dict[str, str]:
        return {axis: f"@c{3 * k + j}@" for j, axis in enumerate("xyz")}

    entities = message["entities"]
    for item in entities:
        item["timestamp"] = {"sec": "@sec@", "nsec": "@nsec@"}
    entities[0]["spheres"][0]["pose"]["position"] = slot(0)
    entities[1]["spheres"][0]["pose"]["position"] = slot(1)
    entities[2]["lines"][0]["points"] = [slot(0), slot(1)]
    text = json.dumps(message, allow_nan=False, separators=(",", ":")).replace("%", "%%")
    for name in ("sec", "nsec", *(f"c{k}" for k in range(6))):
        text = text.replace(f'"@{name}@"', f"%({name})s")
    return text
