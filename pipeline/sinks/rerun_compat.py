"""How a recording is encoded with the Rerun SDK, in one place.

A run's ``.rrd`` holds two stores: the recording and its blueprint. Encoding both with a
recording stream for every file (``RecordingStream.save(default_blueprint=...)`` or a memory
sink) costs about 5 ms a file: the stream's set-up and tear-down, and the blueprint, the same
for every run of a layout, encoded again each time. Instead:

- a layout's blueprint is encoded once per process (:func:`blueprint_storage`, a few per
  sweep) by the SDK, and kept as bytes: its messages and its manifest;
- a run's chunks are encoded by the SDK without a stream (``ChunkStore.write_rrd``);
- the file is the blueprint's messages then the recording's, after one stream header, with
  one footer that lists both stores (:func:`encode`).

The file is what the SDK writes for two stores (``rerun rrd verify`` accepts it; the SDK's
reader opens both stores through the footer, ``tests/test_sink_rerun.py``). Only the framing
is done here, from the RRD layout of rerun-sdk 0.41 (``pyproject.toml`` pins it; the tests
read every file back with the SDK and its CLI, so a format change fails them):

- ``stream header`` (12 bytes: ``RRF2``, version, options), then messages, each a 16-byte
  header (kind ``u64``, length ``u64``) and a protobuf payload: ``SetStoreInfo`` (1),
  ``ArrowMsg`` (2), ``BlueprintActivationCommand`` (3), ``End`` (0);
- the ``End`` payload is an ``RrdFooter``: one ``RrdManifest`` per store (field 1), each a
  dataframe (field 4, LZ4) with a row per chunk, whose ``chunk_byte_offset`` is the absolute
  position of the chunk's message payload in the file;
- a 32-byte stream footer: the ``End`` payload's offset and length (``u64``), its xxHash32
  (seed 7850921), then ``RRF2FOOT`` and the entry count (``u32``).

So the recording's manifest has its chunk offsets moved by the blueprint's length, and the
footer is written anew. No recording stream is opened per file: a worker writing thousands of
recordings starts no threads (``tests/test_sink_rerun.py::test_many_files_do_not_leak_threads``).
"""

from __future__ import annotations

import itertools
import os
import re
import tempfile
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lz4.block
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
import xxhash
from rerun.chunk import Chunk, ChunkStore

from .rrd_file import (
    _COMPRESSION_LZ4,
    _COMPRESSION_NONE,
    _END,
    _FOOTER_BYTES,
    _FOOTER_CRC_SEED,
    _FOOTER_ENTRY,
    _FOOTER_TAIL,
    _HEADER_BYTES,
    _MESSAGE_HEADER,
    _SET_STORE_INFO,
    _STORE_KIND_BLUEPRINT,
    _encode_field,
    _field,
    _fields,
    _first,
)


@dataclass(frozen=True)
class EncodedStore:
    """One store of an ``.rrd`` as bytes, ready to be placed after a stream header."""

    header: bytes  #: the stream header it was encoded with
    messages: bytes  #: its messages, framed, in order
    manifest: bytes  #: its ``RrdManifest``, chunk offsets as if ``messages`` began at byte 12


def blueprint_storage(application_id: str, layout: rrb.Blueprint) -> EncodedStore:
    """``layout`` encoded by the SDK with the command that makes it the recording's default
    (what ``save(default_blueprint=...)`` writes; without it the viewer ignores the blueprint
    and lays the views out itself). Reusable for any number of files."""
    carrier = rr.RecordingStream(application_id, send_properties=False)
    try:
        memory = carrier.memory_recording()
        carrier.send_blueprint(layout, make_active=False, make_default=True)
        data = memory.storage.concat_as_bytes()
    finally:
        _close(carrier)
    # The carrier's own (empty) recording is announced in the stream too: keep the blueprint.
    return _store_of(data, keep=_is_blueprint_message)


def encode(
    application_id: str, recording_id: str, chunks: Iterable[Chunk], blueprint: EncodedStore
) -> bytes:
    """The ``.rrd`` bytes of one recording (``chunks``) with its ``blueprint`` store.

    Parameters
    ----------
    application_id, recording_id : str
        The recording's identity.
    chunks : iterable of rerun.chunk.Chunk
        Its data.
    blueprint : EncodedStore
        From :func:`blueprint_storage`.
    """
    recording = _store_of(_write_store(application_id, recording_id, list(chunks)))
    if recording.header != blueprint.header:
        raise ValueError("the blueprint was encoded with another stream header")
    shift = len(blueprint.messages)
    manifests = [blueprint.manifest, _relocated(recording.manifest, lambda offset: offset + shift)]
    footer = b"".join(_field(1, m) for m in manifests)
    body_end = _HEADER_BYTES + len(blueprint.messages) + len(recording.messages)
    footer_start = body_end + _MESSAGE_HEADER.size
    crc = xxhash.xxh32_intdigest(footer, _FOOTER_CRC_SEED)
    return b"".join(
        [
            blueprint.header,
            blueprint.messages,
            recording.messages,
            _MESSAGE_HEADER.pack(_END, len(footer)),
            footer,
            _FOOTER_ENTRY.pack(footer_start, len(footer), crc),
            _FOOTER_TAIL,
        ]
    )


# --- the SDK ---------------------------------------------------------------------------------

_scratch: tempfile.TemporaryDirectory | None = None
_names = itertools.count()


def _write_store(application_id: str, recording_id: str, chunks: list[Chunk]) -> bytes:
    """The SDK's ``.rrd`` of one store (it writes only to a path: a private scratch file)."""
    global _scratch
    if _scratch is None:  # in memory where the system has it (tmpfs), else the usual place
        shm = Path("/dev/shm")
        where = str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None
        _scratch = tempfile.TemporaryDirectory(  # removed at exit (if it can be: it is empty)
            prefix="tetherlift-rrd-", dir=where, ignore_cleanup_errors=True
        )
    path = Path(_scratch.name) / f"{os.getpid()}-{threading.get_ident()}-{next(_names)}.rrd"
    try:
        store = ChunkStore.from_chunks(chunks)
        try:
            store.write_rrd(path, application_id=application_id, recording_id=recording_id)
        except RuntimeError as exc:  # the SDK's writer says an I/O error as "... (os error N)"
            raise _os_error(exc, path) from exc
        return path.read_bytes()
    finally:
        path.unlink(missing_ok=True)


def _os_error(exc: RuntimeError, path: Path) -> BaseException:
    """The SDK's error as the ``OSError`` it reports (a full /dev/shm, an I/O error: the
    environment's, retried; not a bug), or the error itself when it names no system error."""
    found = re.search(r"\(os error (\d+)\)", str(exc))
    if not found:
        return exc
    number = int(found.group(1))
    return OSError(number, os.strerror(number), str(path))


def _close(stream: Any) -> None:
    """Release a recording stream now: no sinks left (nothing to drop, with a warning, when
    it goes), then the SDK frees the threads of the streams no longer referenced."""
    rr.set_sinks(recording=stream)
    del stream
    import rerun_bindings

    cleanup = getattr(rerun_bindings, "flush_and_cleanup_orphaned_recordings", None)
    if cleanup is not None:
        cleanup()


# --- the RRD framing -------------------------------------------------------------------------


def _messages(data: bytes) -> Iterator[tuple[int, int, int]]:
    """``(kind, start, end)`` of each message after the stream header, up to and with ``End``."""
    position = _HEADER_BYTES
    while True:
        if position + _MESSAGE_HEADER.size > len(data):
            raise ValueError("truncated RRD: no End message")
        kind, length = _MESSAGE_HEADER.unpack_from(data, position)
        end = position + _MESSAGE_HEADER.size + length
        yield kind, position, end
        if kind == _END:
            return
        position = end


def _is_blueprint_message(data: bytes, kind: int, start: int, end: int) -> bool:
    if kind != _SET_STORE_INFO:
        return True
    info = _first(_fields(data[start + _MESSAGE_HEADER.size : end]), 2)  # SetStoreInfo.info
    store_id = _first(_fields(info), 2)  # StoreInfo.store_id
    return _first(_fields(store_id), 1) == _STORE_KIND_BLUEPRINT  # StoreId.kind


def _store_of(data: bytes, keep: Any = None) -> EncodedStore:
    """The one store of an SDK-written ``.rrd``: its messages (those ``keep`` accepts) and its
    manifest, relocated to where the kept messages are."""
    if len(data) < _HEADER_BYTES + _FOOTER_BYTES or data[:4] != b"RRF2":
        raise ValueError("not an RRD stream")
    kept: list[tuple[int, int]] = []
    footer = b""
    for kind, start, end in _messages(data):
        if kind == _END:
            footer = data[start + _MESSAGE_HEADER.size : end]
        elif keep is None or keep(data, kind, start, end):
            kept.append((start, end))
    manifests = [value for number, value in _fields(footer) if number == 1]
    if len(manifests) != 1:
        raise ValueError(f"expected one store's manifest, found {len(manifests)}")
    (manifest,) = manifests
    if keep is None:  # all messages kept, in place
        messages = data[_HEADER_BYTES : kept[-1][1]] if kept else b""
        return EncodedStore(data[:_HEADER_BYTES], messages, bytes(manifest))
    old = np.array([start for start, _ in kept], dtype=np.int64)
    sizes = np.array([end - start for start, end in kept], dtype=np.int64)
    new = _HEADER_BYTES + np.concatenate([[0], np.cumsum(sizes)[:-1]])

    def move(offset: np.ndarray) -> np.ndarray:
        message = np.searchsorted(old, offset, side="right") - 1
        return offset - old[message] + new[message]

    messages = b"".join(data[start:end] for start, end in kept)
    return EncodedStore(data[:_HEADER_BYTES], messages, _relocated(bytes(manifest), move))


def _relocated(manifest: bytes, move: Any) -> bytes:
    """``manifest`` (an ``RrdManifest``) with each chunk's byte offset ``o`` set to
    ``move(o)``; every other field as it was."""
    out = []
    for number, value in _fields(manifest):
        if number != 4:  # RrdManifest.data, a DataframePart
            out.append(_encode_field(number, value))
            continue
        part = dict(_fields(value))
        compression = part.get(3, _COMPRESSION_NONE)
        if compression == _COMPRESSION_LZ4:
            raw = bytearray(lz4.block.decompress(part[2], uncompressed_size=part[4]))
        elif compression == _COMPRESSION_NONE:
            raw = bytearray(part[2])
        else:
            raise ValueError(f"RRD manifest compression {compression} is not known here")
        buffer = pa.py_buffer(raw)
        batch = pa.ipc.open_stream(buffer).read_next_batch()
        column = batch.column("chunk_byte_offset")
        if column.type != pa.uint64() or column.null_count:
            raise ValueError("RRD manifest: unexpected chunk_byte_offset column")
        start = column.buffers()[1].address - buffer.address + 8 * column.offset
        offsets = np.frombuffer(raw, dtype="<u8", count=len(column), offset=start)
        offsets[:] = move(offsets.astype(np.int64)).astype(np.uint64)  # in the buffer itself
        payload = bytes(raw)
        if compression == _COMPRESSION_LZ4:
            payload = lz4.block.compress(payload, store_size=False)
        fields = {**part, 2: payload, 4: len(raw)}
        content = b"".join(_encode_field(n, fields[n]) for n in sorted(fields))
        out.append(_encode_field(4, content))
    return b"".join(out)
