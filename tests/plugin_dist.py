"""A third-party plug-in installed as a real distribution, without pip: its modules and a
``*.dist-info`` (METADATA, RECORD, entry points) in a directory put on ``PYTHONPATH``, as pip
would leave them in site-packages (``importlib.metadata`` finds it, its entry points load)."""

from __future__ import annotations

import base64
import hashlib
import os
from pathlib import Path


def install(
    site: Path,
    name: str,
    files: dict[str, str],
    entry_points: dict[str, dict[str, str]],
    version: str = "0.1.0",
) -> dict[str, str]:
    """Write ``files`` (path under ``site`` -> text) and the distribution ``name``'s
    dist-info; the environment that sees it (``PYTHONPATH=site``)."""
    site.mkdir(parents=True, exist_ok=True)
    for path, text in files.items():
        (site / path).parent.mkdir(parents=True, exist_ok=True)
        (site / path).write_text(text)
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(
        "".join(
            f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()) + "\n"
            for group, points in entry_points.items()
        )
    )
    record = []
    for path in [*files, *(f"{info.name}/{f}" for f in ("METADATA", "entry_points.txt"))]:
        data = (site / path).read_bytes()
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(data)}")
    record.append(f"{info.name}/RECORD,,")
    (info / "RECORD").write_text("\n".join(record) + "\n")
    paths = [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
