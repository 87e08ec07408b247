"""A node's non-volatile parameter memory: what store (0x1010) saved, read back at power-on and reset.

One JSON file per node. Parameters are grouped as CiA 301 groups them for 0x1010/0x1011: communication
(0x1000-0x1FFF), application (0x6000-0x9FFF), manufacturer (0x2000-0x5FFF). Storing a group replaces that
group in the file; restoring a group removes it (the EDS / factory values come back at the next reset).
Writes go to a temporary file renamed over the old one, so a crash never leaves half a file.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from drives.od import FLOAT_TYPES, OdModel, key_text

COMMUNICATION, APPLICATION, MANUFACTURER = "communication", "application", "manufacturer"
GROUPS = (COMMUNICATION, APPLICATION, MANUFACTURER)
#: 0x1010 / 0x1011 sub-index -> groups it covers
SUB_GROUPS = {1: GROUPS, 2: (COMMUNICATION,), 3: (APPLICATION,), 4: (MANUFACTURER,)}
FORMAT = "hil-gateway device parameters"
VERSION = 1


class StorageError(ValueError):
    """A parameter file that cannot be read or written; one line naming the file and the problem."""


def group_of(index: int) -> str | None:
    if 0x1000 <= index <= 0x1FFF:
        return COMMUNICATION
    if 0x2000 <= index <= 0x5FFF:
        return MANUFACTURER
    if 0x6000 <= index <= 0x9FFF:
        return APPLICATION
    return None


class ParameterFile:
    """The parameter file of one node for one EDS."""

    def __init__(self, path, od: OdModel):
        self.path = Path(path)
        self.od = od

    def load(self, groups=GROUPS) -> dict[tuple[int, int], object]:
        """Stored values of the given groups ({} when the file does not exist yet)."""
        data = self._read()
        out: dict[tuple[int, int], object] = {}
        for group in groups:
            for text, value in data["groups"].get(group, {}).items():
                key = self._key(text, value, group)
                out[key] = float(value) if self.od.entries[key].data_type in FLOAT_TYPES else value
        return out

    def store(self, groups, values: dict) -> None:
        data = self._read()
        for group in groups:
            data["groups"][group] = {
                key_text(*e.key): values[e.key] for e in self.od
                if e.storable and group_of(e.index) == group and e.key in values}
        self._write(data)

    def clear(self, groups) -> None:
        data = self._read()
        if not any(g in data["groups"] for g in groups):
            return
        for group in groups:
            data["groups"].pop(group, None)
        self._write(data)

    # ---- file ----

    def _read(self) -> dict:
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return {"format": FORMAT, "version": VERSION, "eds": self.od.name, "groups": {}}
        except OSError as exc:
            raise StorageError(f"parameter file {self.path}: cannot read: {exc.strerror}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise StorageError(f"parameter file {self.path}: not JSON (line {exc.lineno}: {exc.msg})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise StorageError(f"parameter file {self.path}: not a {FORMAT!r} file")
        if data.get("version") != VERSION:
            raise StorageError(f"parameter file {self.path}: version {data.get('version')!r}, expected {VERSION}")
        groups = data.get("groups")
        if not isinstance(groups, dict) or any(g not in GROUPS or not isinstance(v, dict) for g, v in groups.items()):
            raise StorageError(f"parameter file {self.path}: 'groups' must map {', '.join(GROUPS)} to objects")
        return data

    def _write(self, data: dict) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "w", encoding="utf-8") as fp:
                json.dump(data, fp, indent=1, sort_keys=True)
                fp.flush()
                os.fsync(fp.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            raise StorageError(f"parameter file {self.path}: cannot write: {exc.strerror}") from None

    def _key(self, text: str, value, group: str) -> tuple[int, int]:
        where = f"parameter file {self.path}: {group} {text}"
        try:
            index_s, sub_s = text.split(":")
            key = int(index_s, 16), int(sub_s, 16)
        except ValueError:
            raise StorageError(f"{where}: not an object key like 0x6065:00") from None
        e = self.od.entries.get(key)
        if e is None:
            raise StorageError(f"{where}: no such object in {self.od.name}")
        if not e.storable or group_of(e.index) != group:
            raise StorageError(f"{where}: {e.qualname} is not a stored {group} parameter")
        if isinstance(value, float) and math.isnan(value):
            raise StorageError(f"{where}: value is NaN")
        why = e.check_value(value)
        if why is not None:
            raise StorageError(f"{where}: {value!r} does not fit {e.qualname} ({e.type_name}"
                               f"{f', {e.low}..{e.high}' if e.low is not None or e.high is not None else ''})")
        return key
