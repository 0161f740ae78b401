"""The messages of the per-tick path in CDR (XCDR1): sensor_msgs/JointState both ways,
std_msgs/Float64MultiArray both ways, std_msgs/Float64 read, rosgraph_msgs/Clock and
diagnostic_msgs/DiagnosticArray written.

The stage publishes these bytes (rclpy's `publish` takes serialized bytes) instead of a
message object: rclpy converts a JointState field by field on every publish, where filling
a fixed layout is a few copies (docs/benchmarks.md has the node's costs). The
nodes take their commands and feedback as bytes for the same reason, and so that bytes
that are no message are refused and counted (rclpy drops them without a word). The bag
reader decodes recordings with the same layout rules; decoding takes either byte order.

Layout: a 4-byte encapsulation header, then the fields with each primitive aligned to
its size counted from the end of that header; a sequence is a uint32 count followed by
its elements, and a string a uint32 length that includes the terminating NUL.
"""
from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

ENCAPSULATION_LE = b'\x00\x01\x00\x00'  # CDR, little-endian, no options
UNDECODABLE = (struct.error, ValueError, IndexError, UnicodeDecodeError)  # what bad bytes raise
_HEADER = len(ENCAPSULATION_LE)


def _pad(size: int, alignment: int) -> int:
    """Bytes to add after `size` payload bytes (after the encapsulation) to align."""
    return -size % alignment


def _string(text: str, size: int) -> bytes:
    """A CDR string at payload offset `size`, with the padding that aligns its length."""
    data = text.encode() + b'\x00'
    return b'\x00' * _pad(size, 4) + struct.pack('<I', len(data)) + data


def float64_multi_array(values: np.ndarray) -> bytes:
    """A serialized std_msgs/Float64MultiArray with an empty layout and these values (the
    forward_command_controller convention), cheaper to publish than the message."""
    n = len(values)
    # layout.dim (0 elements), layout.data_offset, the data's count, 8-byte alignment
    return ENCAPSULATION_LE + struct.pack('<III', 0, 0, n) + (
        bytes(4) + np.asarray(values, '<f8').tobytes() if n else b'')


def clock(t_ns: int) -> bytes:
    """A serialized rosgraph_msgs/Clock at t_ns [ns]."""
    return ENCAPSULATION_LE + struct.pack('<iI', *divmod(int(t_ns), 1_000_000_000))


def diagnostic_array(t_ns: int, level: int, name: str, message: str, hardware_id: str,
                     values: Mapping[str, object]) -> bytes:
    """A serialized diagnostic_msgs/DiagnosticArray stamped t_ns [ns] with one status of
    this level (0 OK, 1 WARN, 2 ERROR) and these values (as str()).

    A node publishes it once a second between its ticks: built as a message of twenty
    KeyValues and converted by rclpy, it takes a large share of a 1 kHz period from the
    executor thread; these bytes take about half of that.
    """
    # stamp, an empty header.frame_id, one status, its level (an octet) padded to 4
    head = ENCAPSULATION_LE + struct.pack('<iII4xIB3x', *divmod(int(t_ns), 1_000_000_000), 1, 1,
                                          level)
    return b''.join([head, *map(_string4, (name, message, hardware_id)),
                     struct.pack('<I', len(values)),
                     *(_string4(str(x)) for item in values.items() for x in item)])


def _string4(text: str) -> bytes:
    """A CDR string that starts 4-aligned, padded to end so: what follows each string of a
    DiagnosticArray is a uint32 or a string (and after the last, padding is allowed)."""
    data = text.encode()
    return struct.pack('<I', len(data) + 1) + data + bytes(1 + -(len(data) + 1) % 4)


class JointStateEncoder:
    """Serializes JointState messages of fixed names and frame: the stamp and the three
    arrays change, so the bytes before and around them are laid out once per shape.

    Args:
        names: The joint names, in message order.
        frame_id: header.frame_id.
    """

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        prefix = _string(frame_id, 8)  # after stamp.sec and stamp.nanosec
        prefix += b'\x00' * _pad(8 + len(prefix), 4) + struct.pack('<I', len(names))
        for name in names:
            prefix += _string(name, 8 + len(prefix))
        self._names_end = 8 + len(prefix)  # payload offset after the names
        self._prefix = prefix
        self._layouts: dict[tuple[int, int, int], tuple[bytearray, tuple[_Field, ...]]] = {}

    def _layout(self, sizes: tuple[int, int, int]) -> tuple[bytearray, tuple[_Field, ...]]:
        body, fields = bytearray(), []
        size = self._names_end
        for i, n in enumerate(sizes):
            body += b'\x00' * _pad(size + len(body), 4) + struct.pack('<I', n)
            if n:
                body += b'\x00' * _pad(size + len(body), 8)
                fields.append(_Field(i, _HEADER + size + len(body), n))
            body += bytes(8 * n)
        template = bytearray(ENCAPSULATION_LE + bytes(8) + self._prefix + body)
        return template, tuple(fields)

    def encode(self, t_ns: int, position: np.ndarray, velocity: np.ndarray,
               effort: np.ndarray) -> bytes:
        """The serialized message stamped t_ns [ns] (header.stamp) with these float64
        arrays (any lengths, an empty array for an absent field)."""
        sizes = (len(position), len(velocity), len(effort))
        layout = self._layouts.get(sizes)
        if layout is None:
            layout = self._layouts[sizes] = self._layout(sizes)
        template, fields = layout
        struct.pack_into('<iI', template, _HEADER, *divmod(int(t_ns), 1_000_000_000))
        arrays = (position, velocity, effort)
        for i, offset, n in fields:
            if n == 1:  # one joint: packed as a float, cheaper than through an array's bytes
                struct.pack_into('<d', template, offset, arrays[i][0])
            else:
                template[offset:offset + 8 * n] = np.asarray(arrays[i], '<f8').tobytes()
        return bytes(template)


class _Field(NamedTuple):
    """Where the values of one of a JointState's arrays go: its index among position,
    velocity and effort, its payload offset and its length (> 0)."""

    index: int
    offset: int
    n: int


def decode_joint_state(data: bytes) -> tuple[int, list[str], list[np.ndarray]]:
    """The stamp [ns], names and (position, velocity, effort) of a serialized JointState,
    of either byte order."""
    stamp, names, arrays, _ = _decode(data)
    return stamp, names, arrays


class JointStateDecoder:
    """`decode_joint_state` for a stream of one publisher's messages, faster: a message
    with the last one's bytes from the frame_id to the first array and the same array
    sizes has its layout, so only the stamp and the arrays are read."""

    def __init__(self) -> None:
        self._last: _Layout | None = None

    def __call__(self, data: bytes) -> tuple[int, list[str], list[np.ndarray]]:
        last = self._last
        if last is None or not last.fits(data):
            stamp, names, arrays, self._last = _decode(data)
            return stamp, names, arrays
        sec, nanosec = struct.unpack_from(last.endian + 'iI', data, _HEADER)
        return sec * 1_000_000_000 + nanosec, list(last.names), [
            np.frombuffer(data, last.dtype, n, at).astype(float)
            for at, n in zip(last.data_at, last.counts)]


class _Layout(NamedTuple):
    """Where a JointState's parts lie; head and middle: its bytes before the stamp, and
    from the stamp's end to the first count (the frame_id and the names)."""

    head: bytes
    middle: bytes
    endian: str
    dtype: np.dtype
    names: tuple[str, ...]
    count_at: tuple[int, ...]
    counts: tuple[int, ...]
    data_at: tuple[int, ...]

    def fits(self, data: bytes) -> bool:
        """Whether data has this layout (any stamp and array values)."""
        return data.startswith(self.head) and data.startswith(self.middle, _HEADER + 8) and all(
            struct.unpack_from(self.endian + 'I', data, at)[0] == n
            for at, n in zip(self.count_at, self.counts))


def decode_float64(data: bytes) -> float:
    """The value of a serialized std_msgs/Float64, of either byte order."""
    return _Reader(data).unpack('d', 8)


def decode_float64_multi_array(data: bytes) -> np.ndarray:
    """The data of a serialized std_msgs/Float64MultiArray (its layout read past, as
    forward_command_controller does), of either byte order."""
    r = _Reader(data)
    for _ in range(r.uint32()):  # layout.dim: label, size, stride
        r.string()
        r.uint32()
        r.uint32()
    r.uint32()  # layout.data_offset
    return r.float64s()[0]


class _Reader:
    """The fields of serialized bytes in order, each aligned to its size counted from the
    end of the encapsulation header."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.endian = '<' if data[1] == 1 else '>'
        self.pos = _HEADER

    def align(self, n: int) -> None:
        self.pos += _pad(self.pos - _HEADER, n)

    def unpack(self, fmt: str, size: int):
        self.align(size)
        (value,) = struct.unpack_from(self.endian + fmt, self.data, self.pos)
        self.pos += size
        return value

    def uint32(self) -> int:
        return self.unpack('I', 4)

    def string(self) -> str:
        size = self.uint32()
        text = self.data[self.pos:self.pos + size - 1].decode()
        self.pos += size
        return text

    def float64s(self) -> tuple[np.ndarray, int, int]:
        """A float64 sequence (a copy), where its count and its first element lie."""
        count_at = self.pos + _pad(self.pos - _HEADER, 4)
        n = self.uint32()
        if n:
            self.align(8)
        at = self.pos
        values = np.frombuffer(self.data, np.dtype(self.endian + 'f8'), n, at).astype(float)
        self.pos += 8 * n
        return values, count_at, at


def _decode(data: bytes) -> tuple[int, list[str], list[np.ndarray], _Layout]:
    r = _Reader(data)
    sec = r.unpack('i', 4)
    stamp = sec * 1_000_000_000 + r.uint32()
    r.string()  # frame_id
    names = [r.string() for _ in range(r.uint32())]
    arrays, count_at, data_at = [], [], []
    for _ in range(3):
        values, at_count, at = r.float64s()
        arrays.append(values)
        count_at.append(at_count)
        data_at.append(at)
    middle = bytes(data[_HEADER + 8:count_at[0]])
    return stamp, names, arrays, _Layout(bytes(data[:_HEADER]), middle, r.endian,
                                         np.dtype(r.endian + 'f8'), tuple(names),
                                         tuple(count_at), tuple(len(a) for a in arrays),
                                         tuple(data_at))
