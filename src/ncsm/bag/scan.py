"""An MCAP file read record by record, as far as it is intact: for bags cut short (their writer killed).

A complete MCAP file ends with a summary and a footer, which ``rosbags`` needs; a killed writer leaves
neither (and no metadata.yaml), and the last record it started may be cut. ``scan`` reads the data section
from the start (MCAP spec: records are opcode u8, length u64, content; chunks hold schema, channel and
message records) and stops at the first incomplete record.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

try:  # as rosbags does: the standard library's zstd from Python 3.14, its backport before
    from compression import zstd  # type: ignore[import-not-found]
except ImportError:
    from backports import zstd  # type: ignore[import-not-found,no-redef]
from lz4.frame import decompress as lz4_decompress

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06


class ScannedMessage(NamedTuple):
    topic: str
    msgtype: str
    log_ns: int
    data: bytes


class Scan(NamedTuple):
    """The messages read (file order) and whether the file was intact to its footer."""

    messages: list[ScannedMessage]
    complete: bool


class _CutError(Exception):
    """The data ends inside a record."""


def _string(buf: bytes, at: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, at)
    if at + 4 + n > len(buf):
        raise _CutError
    return buf[at + 4:at + 4 + n].decode(), at + 4 + n


def _records(buf: bytes, at: int) -> Iterator[tuple[int, bytes]]:
    """(opcode, content) of the complete records of ``buf`` from ``at``; raises _CutError at an incomplete one."""
    while at < len(buf):
        if at + 9 > len(buf):
            raise _CutError
        op, n = struct.unpack_from("<BQ", buf, at)
        if at + 9 + n > len(buf):
            raise _CutError
        yield op, buf[at + 9:at + 9 + n]
        at += 9 + n


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstd.decompress(data)
    if compression == "lz4":
        return lz4_decompress(data)
    raise ValueError(f"unknown MCAP chunk compression {compression!r}")


def scan(path: Path, wanted: set[str] | None = None) -> Scan:
    """The messages of the MCAP file at ``path`` (on the topics ``wanted``, or all), as far as it is intact.

    Raises ValueError if the file does not start as an MCAP file."""
    buf = path.read_bytes()
    if not buf.startswith(MAGIC):
        raise ValueError("not an MCAP file")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    out: list[ScannedMessage] = []

    def take(op: int, rec: bytes) -> None:
        if op == OP_SCHEMA:
            sid, = struct.unpack_from("<H", rec)
            schemas[sid] = _string(rec, 2)[0]
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", rec)
            topic, _ = _string(rec, 4)
            channels[cid] = (topic, schemas.get(sid, ""))
        elif op == OP_MESSAGE:
            cid, _, log_ns = struct.unpack_from("<HIQ", rec)
            topic, msgtype = channels[cid]
            if wanted is None or topic in wanted:
                out.append(ScannedMessage(topic, msgtype, log_ns, rec[22:]))

    try:
        for op, rec in _records(buf, len(MAGIC)):
            if op == OP_FOOTER:
                return Scan(out, True)
            if op == OP_CHUNK:
                _, _, size, _ = struct.unpack_from("<QQQI", rec)
                compression, at = _string(rec, 28)
                (n,) = struct.unpack_from("<Q", rec, at)
                for inner in _records(_decompress(rec[at + 8:at + 8 + n], compression, size), 0):
                    take(*inner)
            else:
                take(op, rec)
    except (_CutError, struct.error):  # the data ends inside a record: what came before it stands
        pass
    return Scan(out, False)
