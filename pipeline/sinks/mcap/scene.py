"""Foxglove messages: ``SceneUpdate`` (the Earth, the track, the bodies, the released orbit)
and ``FrameTransform`` (the orbiter's frame, for a 3-D panel that follows it).

Frame ``inertial`` (the paper's X-Y-Z), in scene units (:mod:`pipeline.sinks.scene`); frame
``orbiter`` at the orbiter, its axes those of the local frame (``x`` along-track, ``y`` the
orbit normal, ``z`` up). Every message is complete on its own, so seeking shows the latest
state of each topic. The per-frame messages are formatted in bulk from templates built from
the same dicts as the others (:func:`bulk_format`), so their structure cannot drift.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..scene import ORBITER, PAYLOAD, TETHER

FRAME_ID = "inertial"
ORBITER_FRAME_ID = "orbiter"


def rgba(rgb: Sequence[int], alpha: float = 1.0) -> tuple[float, float, float, float]:
    """An RGB 0-255 colour as Foxglove's (r, g, b, a) in 0-1."""
    return (*(round(c / 255.0, 4) for c in rgb), alpha)


def points_json(points: Any) -> str:
    """The JSON array of many points, as :func:`vector` writes each (one ``%`` call)."""
    xyz = np.asarray(points, dtype=float).reshape(-1, 3)
    item = '{"x":%.6f,"y":%.6f,"z":%.6f}'
    return "[" + ",".join([item] * len(xyz)) % tuple(xyz.ravel().tolist()) + "]"


def dumps_with_points(message: dict[str, Any], points: Any) -> bytes:
    """JSON of a message whose one line primitive has empty ``points``, filled with
    ``points`` (bulk-formatted: a track or an orbit has hundreds)."""
    text = json.dumps(message, allow_nan=False, separators=(",", ":"))
    head, marker, tail = text.partition('"points":[]')
    if not marker:
        raise ValueError("no empty points list in the message")
    return (head + '"points":' + points_json(points) + tail).encode()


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


def stamp(time_ns: int) -> dict[str, int]:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


def frame_transform(
    time_ns: int, translation: Sequence[float], rotation_xyzw: Sequence[float]
) -> dict[str, Any]:
    """``foxglove.FrameTransform`` of the orbiter's frame in the inertial frame."""
    return {
        "timestamp": stamp(time_ns),
        "parent_frame_id": FRAME_ID,
        "child_frame_id": ORBITER_FRAME_ID,
        "translation": vector(translation),
        "rotation": dict(zip("xyzw", (round(float(q), 9) for q in rotation_xyzw), strict=True)),
    }


def bodies_message(time_ns: int, orbiter: Any, payload: Any, body: float) -> dict[str, Any]:
    """One ``/scene/bodies`` message: orbiter and payload (spheres) and the tether (a line)."""
    return scene_update(
        entity(time_ns, "orbiter", spheres=[sphere(orbiter, body, rgba(ORBITER))]),
        entity(time_ns, "payload", spheres=[sphere(payload, body, rgba(PAYLOAD))]),
        entity(time_ns, "tether", lines=[line([orbiter, payload], rgba(TETHER), 2.0)]),
    )


#: A marker that no value formats to: where a template's slots go.
_SLOT = -1234567.25


def template_of(message: dict[str, Any], slots: Sequence[tuple[str, str]]) -> tuple[str, list]:
    """A message's JSON with ``%`` slots in place of the numbers at ``slots``.

    ``slots`` are ``(path, format)``: a dotted path into ``message`` (list items by index),
    ``"d"`` (integer) or ``"f"`` (6 decimals) or ``"q"`` (9 decimals). Returns the template and
    the slots in the order they appear in it.
    """
    marked = json.loads(json.dumps(message))
    for k, (path, _) in enumerate(slots):
        node: Any = marked
        *parents, leaf = path.split(".")
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]
        key: Any = int(leaf) if isinstance(node, list) else leaf
        node[key] = _SLOT - k
    text = json.dumps(marked, allow_nan=False, separators=(",", ":")).replace("%", "%%")
    order = []
    for k, (_, fmt) in enumerate(slots):
        marker = repr(_SLOT - k)
        position = text.index(marker)
        order.append((position, k))
        text = text.replace(marker, {"d": "%d", "f": "%.6f", "q": "%.9f"}[fmt], 1)
    # Slots are filled in the order they appear in the text.
    return text, [k for _, k in sorted(order)]


def bulk_format(template: str, order: list[int], columns: Sequence[np.ndarray]) -> list[bytes]:
    """One message per row: ``template`` filled with row ``i`` of each column (one ``%`` call
    for all rows)."""
    n = len(columns[0])
    if n == 0:
        return []
    table = np.empty((n, len(order)), dtype=object)
    for j, k in enumerate(order):
        table[:, j] = columns[k].tolist()
    text = "\n".join([template] * n) % tuple(table.ravel().tolist())
    return [m.encode() for m in text.split("\n")]
