"""Workarounds for the Rerun SDK, in one place, behind a version check.

rerun-sdk 0.41's ``RecordingStream.save(path, default_blueprint=...)`` builds the blueprint in
a recording stream that it never closes: two threads and about 1 MB for every file, which adds
up in a worker writing thousands of recordings (1,206 threads after 300 files, measured).
:func:`save_with_blueprint` does what ``save`` does (``rerun.sinks.save``,
``create_in_memory_blueprint``) and then disconnects that stream. It needs private calls, so
it is used only on the versions known to leak (:data:`WORKAROUND`); elsewhere the public call
runs. ``tests/test_sink_rerun.py::test_the_public_save_still_leaks`` fails on the first
version that no longer leaks: then this module can go.
"""

from __future__ import annotations

from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

LEAKY_VERSIONS = ("0.41.",)


def _private_api() -> bool:
    try:
        import rerun_bindings
    except ImportError:
        return False
    return (
        hasattr(rr.RecordingStream, "_from_native")
        and hasattr(rrb.Blueprint, "_log_to_stream")
        and all(
            hasattr(rerun_bindings, f)
            for f in ("new_blueprint", "save", "flush_and_cleanup_orphaned_recordings")
        )
    )


#: The workaround applies: a leaky version whose private calls are the ones it uses.
WORKAROUND = rr.__version__.startswith(LEAKY_VERSIONS) and _private_api()


def save_with_blueprint(rec: rr.RecordingStream, path: Path, layout: rrb.Blueprint) -> None:
    """``rec.save(path, default_blueprint=layout)``, without leaking the blueprint's stream."""
    if not WORKAROUND:
        rec.save(path, default_blueprint=layout)
        return
    import rerun_bindings

    stream = rr.RecordingStream._from_native(
        rerun_bindings.new_blueprint(
            application_id=rec.get_application_id(),
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
        )
    )
    try:
        stream.set_time("blueprint", sequence=0)
        layout._log_to_stream(stream)
        storage = stream.memory_recording().storage
        rerun_bindings.save(
            path=str(path), default_blueprint=storage, recording=rec.to_native(), write_footer=True
        )
    finally:
        stream.disconnect()


def close(rec: rr.RecordingStream) -> None:
    """Disconnect ``rec`` (closing its file) and free the SDK's threads of orphaned streams."""
    rec.disconnect()
    if WORKAROUND:
        import rerun_bindings

        rerun_bindings.flush_and_cleanup_orphaned_recordings()
