"""How a recording is encoded with the Rerun SDK, in one place.

A run's ``.rrd`` holds two stores: the recording and its blueprint. The public
``RecordingStream.save(path, default_blueprint=...)`` encodes the blueprint again for every
file, opens a file sink and, on rerun-sdk 0.41, leaks the blueprint's stream (two threads and
about 1 MB a file: 1,206 threads after 300 files, measured). Instead:

- a blueprint is encoded once per layout into an in-memory store (:func:`blueprint_storage`,
  kept for the life of the process: a handful per sweep);
- a run's chunks go to a short-lived recording stream with an in-memory sink, and the file's
  bytes are the blueprint's store followed by the recording's, with one footer
  (``concat_as_bytes``, what the SDK itself does for notebooks) (:func:`encode`).

The stream's sinks are then removed (so that it has nothing left to drop, with a warning, when
it goes) and the SDK's orphaned streams are released every few files, so that a worker
writing thousands of recordings keeps a bounded thread count
(``tests/test_sink_rerun.py::test_many_files_do_not_leak_threads``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk


def blueprint_storage(application_id: str, layout: rrb.Blueprint) -> Any:
    """``layout`` as an in-memory store that holds the blueprint and the command that makes
    it the recording's default (what ``save(default_blueprint=...)`` writes; without it the
    viewer ignores the blueprint and lays the views out itself). Reusable: never drained."""
    carrier = rr.RecordingStream(application_id, send_properties=False)
    memory = carrier.memory_recording()
    carrier.send_blueprint(layout, make_active=False, make_default=True)
    _CARRIERS.append(carrier)  # kept alive: its storage is read for every file of the layout
    return memory


_CARRIERS: list[Any] = []


def encode(
    application_id: str, recording_id: str, chunks: Iterable[Chunk], blueprint: Any
) -> bytes:
    """The ``.rrd`` bytes of one recording (``chunks``) with its ``blueprint`` store.

    Parameters
    ----------
    application_id, recording_id : str
        The recording's identity.
    chunks : iterable of rerun.chunk.Chunk
        Its data.
    blueprint : rerun.MemoryRecording
        From :func:`blueprint_storage`.
    """
    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    try:
        memory = rec.memory_recording()
        rec.send_chunks(list(chunks))
        return blueprint.storage.concat_as_bytes(memory.storage)
    finally:
        # No sinks left: nothing for the stream to drop (with a warning) when it goes. Then
        # the SDK frees the threads of the streams no longer referenced.
        rr.set_sinks(recording=rec)
        del rec
        _release_orphans()


#: Streams left to the SDK between two clean-ups (each holds two threads until then; a
#: clean-up costs about as much as encoding a run, so it is done once for several files).
RELEASE_EVERY = 8
_pending = 0


def _release_orphans() -> None:
    """Free the threads of streams no longer referenced (the SDK keeps them otherwise), once
    every :data:`RELEASE_EVERY` files: a worker's thread count stays bounded."""
    global _pending
    _pending += 1
    if _pending < RELEASE_EVERY:
        return
    _pending = 0
    import rerun_bindings

    cleanup = getattr(rerun_bindings, "flush_and_cleanup_orphaned_recordings", None)
    if cleanup is not None:
        cleanup()
