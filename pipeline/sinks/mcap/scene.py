"""Foxglove messages: ``SceneUpdate`` (the Earth, the track, the bodies, the released orbit)
and ``FrameTransform`` (the orbiter's frame, for a 3-D panel that follows it).

Frame ``inertial`` (the paper's X-Y-Z), in scene units (:mod:`pipeline.sinks.scene`); frame
``orbiter`` at the orbiter, its axes those of the local frame (``x`` along-track, ``y`` the
orbit normal, ``z`` up). Every message is complete on its own, so seeking shows the latest
state of each topic. The per-frame messages are formatted in bulk from templates built from
the same dicts as the others (:func:`template_of`, :func:`fill`), so their structure cannot
drift; their numbers are fixed-width fields (:mod:`.numbers`), so that a channel's messages
are the rows of one byte array.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..scene import ORBITER, PAYLOAD, TETHER
from . import numbers

FRAME_ID = "inertial"
ORBITER_FRAME_ID = "orbiter"


def rgba(rgb: Sequence[int], alpha: float = 1.0) -> tuple[float, float, float, float]:
    """An RGB 0-255 colour as Foxglove's (r, g, b, a) in 0-1."""
    return (*(round(c / 255.0, 4) for c in rgb), alpha)


#: One point of a line, as :func:`vector` writes it, with a slot per coordinate.
_POINT = numbers.Template([b'{"x":', b',"y":', b',"z":', b"},"])


def points_json(points: Any) -> bytes:
    """The JSON array of many points, as :func:`vector` writes each (formatted in bulk)."""
    xyz = np.asarray(points, dtype=float).reshape(-1, 3)
    if not len(xyz):
        return b"[]"
    fields = numbers.fixed(xyz, 6).reshape(len(xyz), 3, -1)
    items = _POINT.fill([fields[:, 0], fields[:, 1], fields[:, 2]]).tobytes()
    return b"[" + items[:-1] + b"]"  # without the last comma


def dumps_with_points(message: dict[str, Any], points: Any) -> bytes:
    """JSON of a message whose one line primitive has empty ``points``, filled with
    ``points`` (bulk-formatted: a track or an orbit has hundreds)."""
    text = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
    head, marker, tail = text.partition(b'"points":[]')
    if not marker:
        raise ValueError("no empty points list in the message")
    return head + b'"points":' + points_json(points) + tail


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


def template_of(message: dict[str, Any], slots: Sequence[str]) -> tuple[numbers.Template, list]:
    """A message's JSON with slots in place of the numbers at ``slots``.

    ``slots`` are dotted paths into ``message`` (list items by index). Returns the
    :class:`~.numbers.Template` (the JSON around the slots) and the slots in the order they
    appear in it (indexes into ``slots``).
    """
    marked = json.loads(json.dumps(message))
    for k, path in enumerate(slots):
        node: Any = marked
        *parents, leaf = path.split(".")
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]
        key: Any = int(leaf) if isinstance(node, list) else leaf
        node[key] = _SLOT - k
    text = json.dumps(marked, allow_nan=False, separators=(",", ":"))
    found = sorted((text.index(repr(_SLOT - k)), k) for k in range(len(slots)))
    pieces, position = [], 0
    for start, k in found:
        pieces.append(text[position:start].encode())
        position = start + len(repr(_SLOT - k))
    pieces.append(text[position:].encode())
    return numbers.Template(pieces), [k for _, k in found]


def fill(template: numbers.Template, order: list[int], fields: Sequence[np.ndarray]) -> np.ndarray:
    """One message per row: ``template`` filled with ``fields[k]`` (an ``(N, width)`` field
    array, :mod:`.numbers`) at slot ``k``; an ``(N, length)`` byte array."""
    return template.fill([fields[k] for k in order])
