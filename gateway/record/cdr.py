"""Fixed-size CDR messages as numpy structured types, for writing many messages in one go.

A message whose strings and array lengths stay the same for a whole run (the joint names, the frame ids,
six joints) has the same byte layout every time. We lay it out once, as rosbags' CDR serializer would
(little endian, XCDR1, each primitive aligned to its size counted from the end of the 4-byte encapsulation
header), keep the constant bytes in a template and the varying fields as named slots; a block of N
messages is then N template rows with the slots filled by whole-array assignments. Tests check the
bytes against ``Typestore.serialize_cdr``.
"""
from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"      # CDR little endian


class CdrLayout:
    """Builder of one fixed-size CDR message: call the field methods in the message's field order."""

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)
        self.slots: dict[str, tuple[int, str, tuple]] = {}   # name -> (byte offset, numpy type, shape)

    def _align(self, size: int) -> None:
        pad = (-(len(self.buf) - 4)) % size
        self.buf += bytes(pad)

    def _slot(self, name: str, code: str, shape: tuple, count: int) -> None:
        if name in self.slots:
            raise ValueError(f"CDR slot {name!r} defined twice")
        size = np.dtype(code).itemsize
        self._align(size)
        self.slots[name] = (len(self.buf), code, shape)
        self.buf += bytes(size * count)

    def value(self, name: str, code: str) -> "CdrLayout":
        """One primitive (numpy type code such as '<f8', '<u4', 'u1')."""
        self._slot(name, code, (), 1)
        return self

    def values(self, name: str, code: str, n: int) -> "CdrLayout":
        """n consecutive primitives of one type (e.g. Point x, y, z), as one slot of shape (n,)."""
        self._slot(name, code, (n,), n)
        return self

    def array(self, name: str, code: str, n: int) -> "CdrLayout":
        """A sequence (T[]) of fixed length n for this run: its length prefix is constant."""
        self._align(4)
        self.buf += struct.pack("<I", n)
        if n:
            self._slot(name, code, (n,), n)
        return self

    def string(self, text: str) -> "CdrLayout":
        """A constant string."""
        data = text.encode("utf-8") + b"\x00"
        self._align(4)
        self.buf += struct.pack("<I", len(data)) + data
        return self

    def strings(self, texts) -> "CdrLayout":
        """A constant sequence of strings."""
        self._align(4)
        self.buf += struct.pack("<I", len(texts))
        for text in texts:
            self.string(text)
        return self

    def header(self, frame_id: str, prefix: str = "") -> "CdrLayout":
        """std_msgs/Header: slots ``sec``, ``nanosec``; frame_id constant."""
        return self.value(prefix + "sec", "<i4").value(prefix + "nanosec", "<u4").string(frame_id)

    @property
    def size(self) -> int:
        return len(self.buf)

    def dtype(self, base: int = 0, prefix: str = "") -> dict:
        """The slots as a numpy 'names/formats/offsets' spec, shifted by base bytes."""
        names, formats, offsets = [], [], []
        for name, (off, code, shape) in self.slots.items():
            names.append(prefix + name)
            formats.append((code, shape) if shape else code)
            offsets.append(base + off)
        return {"names": names, "formats": formats, "offsets": offsets}


def split_ns(ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """builtin_interfaces/Time (sec, nanosec) of integer nanoseconds."""
    ns = np.asarray(ns, dtype=np.int64)
    return ns // 1_000_000_000, ns % 1_000_000_000


def quaternions(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 4) unit quaternions (x, y, z, w), w ≥ 0 (Shepperd's branches)."""
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    # the largest of 4w², 4x², 4y², 4z² gives a well-conditioned division
    cand = np.stack([1.0 + tr, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(R)), k], 1e-300))
    d21, d02, d10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    s01, s02, s12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    for branch, (x, y, z, w) in enumerate((
            (d21, d02, d10, None), (None, s01, s02, d21), (s01, None, s12, d02), (s02, s12, None, d10))):
        sel = k == branch
        if not sel.any():
            continue
        ss = s[sel]
        comps = [x, y, z, w]
        for j in range(4):
            q[sel, j] = 0.25 * ss if comps[j] is None else comps[j][sel] / ss
    q *= np.where(q[:, 3:4] < 0.0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)
