"""An MCAP file built in memory, its messages packed in bulk.

The ``mcap`` package's :class:`mcap.writer.Writer` costs a Python call, a record object and a
dozen ``struct.pack`` per message, most of a run's recording time with hundreds of
messages a run. Here a channel's messages are given at once, as their log times and payloads
(the rows of one byte array: a channel's messages have one length); the channel's records are
the rows of one byte array too (a NumPy structured header, then the payload), the chunk is one
``bytes.join`` of rows in log-time order, the message indexes are arrays. The schema and
channel records, the same for every run, are serialised once. Every other record (header,
chunk, indexes, statistics, metadata, summary offsets, footer) is serialised by the ``mcap``
package's own record classes, so the layout is the reference one: one zstd chunk holding
the messages in log-time order, its message indexes, the metadata, a summary section with
schemas, channels, statistics, chunk and metadata indexes and summary offsets, CRCs for the
chunk, the data section and the summary (MCAP specification, version 0).
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"

# Message record: opcode, record length, channel id, sequence, log time, publish time (31 bytes).
_MESSAGE_HEADER = np.dtype(
    [("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
     ("log_time", "<u8"), ("publish_time", "<u8")]
)  # fmt: skip
_MESSAGE_FIXED = _MESSAGE_HEADER.itemsize - 9  # the record's content before the payload
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])

#: One compressor per process (making one costs more than compressing a run's chunk).
_ZSTD = zstandard.ZstdCompressor(level=1)


@dataclass
class _Messages:
    channel_id: int
    log_time_ns: np.ndarray
    payloads: np.ndarray  #: (N, length) bytes, one message a row


def _prefix(schemas: Sequence[Schema], channels: Sequence[Channel]) -> tuple[bytes, bytes]:
    """The schema records and the channel records (the same for every run: made once); the
    chunk opens with them and the summary repeats them."""
    key = (tuple((s.id, s.name, s.encoding, s.data) for s in schemas),
           tuple((c.id, c.topic, c.message_encoding, c.schema_id, tuple(c.metadata.items()))
                 for c in channels))  # fmt: skip
    prefix = _PREFIXES.get(key)
    if prefix is None:
        parts = []
        for records in (schemas, channels):
            builder = RecordBuilder()
            for record in records:
                record.write(builder)
            parts.append(builder.end())
        prefix = _PREFIXES[key] = (parts[0], parts[1])
        if len(_PREFIXES) > 16:
            _PREFIXES.pop(next(iter(_PREFIXES)))
    return prefix


_PREFIXES: dict[tuple, tuple[bytes, bytes]] = {}


@dataclass
class McapBuilder:
    """Collect a file's records, then :meth:`to_bytes` writes them all in one pass."""

    profile: str = ""
    library: str = ""
    _schemas: list[Schema] = field(default_factory=list)
    _channels: list[Channel] = field(default_factory=list)
    _messages: list[_Messages] = field(default_factory=list)
    _metadata: list[Metadata] = field(default_factory=list)

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        return schema.id

    def add_channel(
        self,
        topic: str,
        schema_id: int,
        message_encoding: str,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            metadata=dict(metadata or {}),
            schema_id=schema_id,
        )
        self._channels.append(channel)
        return channel.id

    def add_messages(self, channel_id: int, log_time_ns: Sequence[int], payloads: np.ndarray):
        """Messages of one channel: ``log_time = publish_time``, sequence numbers 0, 1, ...;
        ``payloads`` are the rows of an ``(N, length)`` byte array."""
        times = np.asarray(log_time_ns, dtype=np.uint64)
        payloads = np.asarray(payloads, dtype=np.uint8)
        if payloads.ndim != 2 or times.shape != (payloads.shape[0],):
            raise ValueError(f"{payloads.shape} payloads but {times.size} log times")
        if len(payloads):
            self._messages.append(_Messages(channel_id, times, payloads))

    def add_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        self._metadata.append(Metadata(name=name, metadata=dict(metadata)))

    def _chunk_records(self) -> tuple[bytes, dict[int, np.ndarray], int, int]:
        """The chunk's uncompressed records (schemas, channels, then every message in log-time
        order), the message index of each channel, and the first and last log times."""
        head = b"".join(_prefix(self._schemas, self._channels))
        if not self._messages:
            return head, {}, 0, 0
        width = _MESSAGE_HEADER.itemsize
        records = []  # each channel's message records, one a row: header then payload
        for m in self._messages:
            n, length = m.payloads.shape
            header = np.empty(n, dtype=_MESSAGE_HEADER)
            header["op"] = Opcode.MESSAGE
            header["length"] = length + _MESSAGE_FIXED
            header["channel"] = m.channel_id
            header["sequence"] = np.arange(n, dtype=np.uint32)
            header["log_time"] = header["publish_time"] = m.log_time_ns
            rows = np.empty((n, width + length), dtype=np.uint8)
            rows[:, :width] = header.view(np.uint8).reshape(n, width)
            rows[:, width:] = m.payloads
            records.append(rows)
        which = np.concatenate([np.full(len(r), k) for k, r in enumerate(records)])
        row = np.concatenate([np.arange(len(r)) for r in records])
        log_time = np.concatenate([m.log_time_ns for m in self._messages])
        channel = np.array([m.channel_id for m in self._messages])[which]
        order = np.lexsort((row, channel, log_time))  # by time, then channel, sequence
        sizes = np.array([r.shape[1] for r in records])
        views = [memoryview(r.reshape(-1)) for r in records]
        record_sizes = sizes[which[order]]  # int64
        starts = row[order] * record_sizes
        ends = starts + record_sizes
        slices = map(lambda k, a, b: views[k][a:b],
                     which[order].tolist(), starts.tolist(), ends.tolist())  # fmt: skip
        parts = [head, *slices]
        record_sizes = record_sizes.astype(np.uint64)
        offsets = len(head) + np.concatenate([[0], np.cumsum(record_sizes[:-1])]).astype(np.uint64)
        indexes = {}
        for k, m in enumerate(self._messages):
            mine = which[order] == k
            entries = np.empty(int(mine.sum()), dtype=_INDEX_ENTRY)
            entries["log_time"] = log_time[order][mine]
            entries["offset"] = offsets[mine]
            indexes[m.channel_id] = entries
        return b"".join(parts), indexes, int(log_time.min()), int(log_time.max())

    def to_bytes(self) -> bytes:
        """The whole file."""
        data = RecordBuilder()
        Header(profile=self.profile, library=self.library).write(data)
        records, indexes, start, end = self._chunk_records()
        compressed = _ZSTD.compress(records)
        out = [MAGIC, data.end()]
        position = len(MAGIC) + len(out[1])

        chunk_builder = RecordBuilder()
        Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=start,
            message_end_time=end,
            uncompressed_crc=zlib.crc32(records),
            uncompressed_size=len(records),
        ).write(chunk_builder)
        chunk = chunk_builder.end()
        chunk_start, position = position, position + len(chunk)
        out.append(chunk)

        index_offsets: dict[int, int] = {}
        index_parts = []
        for channel_id, entries in indexes.items():
            index_offsets[channel_id] = position
            body = entries.tobytes()
            # MessageIndex: channel id u16, then the (log_time, offset) array with its byte length.
            content = np.uint16(channel_id).tobytes() + np.uint32(len(body)).tobytes() + body
            record = bytes([Opcode.MESSAGE_INDEX]) + np.uint64(len(content)).tobytes() + content
            index_parts.append(record)
            position += len(record)
        out += index_parts

        metadata_indexes = []
        for record in self._metadata:
            builder = RecordBuilder()
            record.write(builder)
            blob = builder.end()
            metadata_indexes.append(
                MetadataIndex(offset=position, length=len(blob), name=record.name)
            )
            out.append(blob)
            position += len(blob)

        end_builder = RecordBuilder()
        DataEnd(data_section_crc=zlib.crc32(b"".join(out))).write(end_builder)
        data_end = end_builder.end()
        out.append(data_end)
        position += len(data_end)

        summary_start = position
        summary = RecordBuilder()
        groups: list[SummaryOffset] = []
        # The schemas and channels as the chunk has them (serialised once), then the rest.
        schema_records, channel_records = _prefix(self._schemas, self._channels)
        for opcode, records in ((Opcode.SCHEMA, schema_records),
                                (Opcode.CHANNEL, channel_records)):  # fmt: skip
            if records:
                groups.append(SummaryOffset(opcode, summary_start + summary.count, len(records)))
                summary.write(records)

        def group(opcode: int, records: Sequence) -> None:
            if not records:
                return
            begin = summary.count
            for record in records:
                record.write(summary)
            groups.append(SummaryOffset(opcode, summary_start + begin, summary.count - begin))

        counts = {m.channel_id: m.log_time_ns.size for m in self._messages}
        statistics = Statistics(
            message_count=sum(counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata),
            chunk_count=1,
            message_start_time=start,
            message_end_time=end,
            channel_message_counts=counts,
        )
        chunk_index = ChunkIndex(
            message_start_time=start,
            message_end_time=end,
            chunk_start_offset=chunk_start,
            chunk_length=len(chunk),
            message_index_offsets=index_offsets,
            message_index_length=sum(map(len, index_parts)),
            compression="zstd",
            compressed_size=len(compressed),
            uncompressed_size=len(records),
        )
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, [chunk_index])
        group(Opcode.METADATA_INDEX, metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for offset in groups:
            offset.write(summary)
        summary_bytes = summary.end()
        # The footer's CRC covers the summary and the footer's fields before it.
        footer_fields = np.array([summary_start, summary_offset_start], dtype="<u8").tobytes()
        crc = zlib.crc32(bytes([Opcode.FOOTER]) + np.uint64(20).tobytes() + footer_fields,
                         zlib.crc32(summary_bytes))  # fmt: skip
        footer = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(footer)  # fmt: skip
        return b"".join([*out, summary_bytes, footer.end(), MAGIC])
