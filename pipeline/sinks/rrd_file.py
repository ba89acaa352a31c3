"""The framing of an ``.rrd`` file that tells whether it is whole, without the Rerun SDK.

A cached study asks this of every recording it keeps; importing the SDK for it cost a command
about a second. The layout (rerun-sdk 0.41) is described in :mod:`pipeline.sinks.rerun_compat`,
which writes the files and uses the same framing and protobuf reading.
"""

from __future__ import annotations

import os
import struct
from typing import Any

import xxhash

_HEADER_BYTES = 12
_MESSAGE_HEADER = struct.Struct("<QQ")
_END, _SET_STORE_INFO, _ARROW_MSG = 0, 1, 2
_STORE_KIND_BLUEPRINT = 2
_FOOTER_ENTRY = struct.Struct("<QQI")
_FOOTER_TAIL = b"RRF2FOOT" + struct.pack("<I", 1)
_FOOTER_BYTES = _FOOTER_ENTRY.size + len(_FOOTER_TAIL)
_FOOTER_CRC_SEED = 7850921  # "RERUN" in base 26
_COMPRESSION_NONE, _COMPRESSION_LZ4 = 1, 2


def is_whole(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a whole ``.rrd`` as :func:`pipeline.sinks.rerun_compat.encode`
    frames it: the stream header, and at the end the stream footer, whose ``End`` message and
    checksummed ``RrdFooter`` (with a manifest) sit where it says. Reads the footer only (a
    truncated, empty or foreign file fails); the tests read every file whole with the SDK."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
            size = fh.seek(0, os.SEEK_END)
            if head != b"RRF2" or size < _HEADER_BYTES + _MESSAGE_HEADER.size + _FOOTER_BYTES:
                return False
            fh.seek(size - _FOOTER_BYTES)
            tail = fh.read(_FOOTER_BYTES)
            start, length, crc = _FOOTER_ENTRY.unpack_from(tail)
            if tail[_FOOTER_ENTRY.size :] != _FOOTER_TAIL or start + length != size - _FOOTER_BYTES:
                return False
            if start - _MESSAGE_HEADER.size < _HEADER_BYTES:
                return False
            fh.seek(start - _MESSAGE_HEADER.size)
            kind, stated = _MESSAGE_HEADER.unpack(fh.read(_MESSAGE_HEADER.size))
            footer = fh.read(length)
    except OSError:
        return False
    if kind != _END or stated != length or xxhash.xxh32_intdigest(footer, _FOOTER_CRC_SEED) != crc:
        return False
    try:
        return any(number == 1 for number, _ in _fields(footer))
    except (ValueError, IndexError):
        return False


# --- protobuf, the little of it needed -------------------------------------------------------


def _varint(data: bytes, position: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[position]
        position += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, position


def _fields(data: bytes) -> list[tuple[int, Any]]:
    """``(field number, value)`` of a protobuf message: ints for varints, bytes for
    length-delimited fields (the only wire types in the messages read here)."""
    fields, position = [], 0
    while position < len(data):
        key, position = _varint(data, position)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, position = _varint(data, position)
        elif wire == 2:
            length, position = _varint(data, position)
            value, position = bytes(data[position : position + length]), position + length
        else:  # fixed64/fixed32 (Tuid) occur only in messages that are copied whole
            raise ValueError(f"protobuf wire type {wire} in a message read here")
        fields.append((number, value))
    return fields


def _first(fields: list[tuple[int, Any]], number: int) -> Any:
    return next((value for n, value in fields if n == number), b"")


def _to_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | 0x80 if value else byte)
        if not value:
            return bytes(out)


def _field(number: int, value: bytes) -> bytes:
    return _to_varint(number << 3 | 2) + _to_varint(len(value)) + value


def _encode_field(number: int, value: int | bytes) -> bytes:
    if isinstance(value, int):
        return _to_varint(number << 3) + _to_varint(value)
    return _field(number, value)
