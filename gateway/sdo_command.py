"""``hil sdo``: commissioning access to one node's object dictionary over SDO, and DCF parameter files.

    hil sdo --bus SPEC [--eds PATH] [--timeout S] [--block] NODE ACTION ...

ACTION is read, write, dump, save, load, store or restore (``hil sdo --help``). Objects are named by
index:sub or by their EDS name; values are typed by the EDS. The lead's gateway/cli.py registers the command
with ``add_parser(subparsers)`` and runs it with ``run(args)``, which returns the exit code: 0 done,
1 failure (no answer, refused by the node, a DCF that cannot be read), 2 usage (bus spec, EDS, object name,
a value that does not fit its object). Every error is one line on stderr.
"""
from __future__ import annotations

import argparse
import difflib
import math
import re
import struct
import sys
from dataclasses import dataclass, field

import can

import drives
from gateway.arguments import node_id, positive
from drives.od import (BOOLEAN, BYTES_TYPES, FLOAT_TYPES, REAL32, STRING_TYPES, VISIBLE_STRING, Entry, OdError,
                       OdLookupError, OdModel, key_text)
from drives.pdo import INVALID
from gateway.bus import BusSpec, BusSpecError, open_bus
from gateway.dcf import (INT_RANGES, REAL32_MAX, SIGNED_TYPES, Dcf, DcfError, DcfValue, PdoGroup, hex_view,
                         load_plan, read_dcf, real_text, write_dcf)
from gateway.protocol import abort as ab
from gateway.sdo_client import BusFrameIO, SdoAbortedError, SdoClient, SdoError, SdoTimeoutError

SAVE = 0x65766173        # "save", little-endian ASCII, for 0x1010
LOAD = 0x64616F6C        # "load", for 0x1011
EMCY_COB_ID = 0x1014
DEFAULT_TIMEOUT = 0.5    # s per SDO response


class CommandError(Exception):
    """A failure to report as one line; ``code`` is the exit code."""
    code = 1


class UsageError(CommandError):
    code = 2


# ---- the command line ----

_EPILOG = """\
objects: 0x6064, 6064:00, 0x1018:4, or an EDS name: "Position actual value", "Identity object.Serial number"
values:  decimal, 0x hex (two's complement for signed types), floats, text; checked against the EDS type and
         limits before anything is sent
examples:
  hil sdo --bus socketcan:vcan0 5 read 0x6041 "Position actual value"
  hil sdo --bus socketcan:vcan0 5 write "Following error window" 5000
  hil sdo --bus socketcan:vcan0@1000000 5 save axis5.dcf
  hil sdo --bus socketcan:vcan0 6 load axis5.dcf --store
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sdo`` and its actions on ``subparsers`` (from ArgumentParser.add_subparsers)."""
    p = subparsers.add_parser(
        "sdo", help="read/write a node's object dictionary over SDO; save/load DCF parameter files",
        description="Commissioning access to one CANopen node: read and write its objects by index or EDS\n"
                    "name, dump them, save its configuration as a CiA 306 DCF and load one back.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bus", required=True, metavar="SPEC",
                   help="bus spec INTERFACE:CHANNEL[@BITRATE], e.g. virtual:rig0, socketcan:vcan0@1000000")
    p.add_argument("--eds", default=str(drives.SERVO_EDS), metavar="PATH",
                   help="the node's EDS (default: the simulated servo drive's, drives/eds/servo.eds)")
    p.add_argument("--timeout", type=positive("timeout", "s", maximum=60), default=DEFAULT_TIMEOUT, metavar="S",
                   help=f"seconds to wait for each SDO response (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--block", action="store_true", help="use SDO block transfers for every read and write")
    p.add_argument("node", type=node_id, metavar="NODE", help="node id 1..127")
    actions = p.add_subparsers(dest="sdo_action", metavar="ACTION", required=True)
    a = actions.add_parser("read", help="read objects, typed by the EDS, with name and unit")
    a.add_argument("objects", nargs="+", metavar="OBJ", help="index:sub or EDS name")
    a = actions.add_parser("write", help="write one object; the value is checked against the EDS first")
    a.add_argument("object", metavar="OBJ", help="index:sub or EDS name")
    a.add_argument("value", metavar="VALUE", help="decimal, 0x hex, float or text as the object's type needs "
                                                  "(put -- before a value that starts with '-' and is no number)")
    a = actions.add_parser("dump", help="every readable object with its value; refusals listed with their code")
    a.add_argument("--all", action="store_true",
                   help="also the sub-index counts and the unused entries after them (error history, PDO maps)")
    a = actions.add_parser("save", help="the node's configuration as a CiA 306 DCF (the EDS with ParameterValue=)")
    a.add_argument("file", metavar="FILE.dcf")
    a.add_argument("--all", action="store_true",
                   help="a value for every readable object, not only the storable parameters: a record of the "
                        "node (loading it skips read-only values the node already has and reports the others "
                        "as refused)")
    a.add_argument("--name", metavar="NAME", help="[DeviceComissioning] NodeName (default 'node N')")
    a = actions.add_parser(
        "load", help="write every ParameterValue of a DCF to the node, PDOs by the CiA 301 procedure",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write every ParameterValue of a DCF to the node, in this order: communication objects,\n"
                    "manufacturer objects, the unit objects (0x6075/76, 0x608F, 0x6091/92), modes of operation,\n"
                    "the other application objects, then each PDO: COB-ID bit 31 set, communication subs, mapping\n"
                    "sub 0 = 0, entries, sub 0 = n, COB-ID (a PDO with a refused entry is left disabled).\n"
                    "Not written: 0x1003/0x1010/0x1011 (history, commands), the controlword and set-points, and\n"
                    "read-only values the node already has. $NODEID values follow NODE. Each refusal is printed\n"
                    "with file:line and the node's abort code; a summary line ends: written, skipped, refused.")
    a.add_argument("file", metavar="FILE.dcf")
    a.add_argument("--keep-going", action="store_true",
                   help="go on after a refused entry (default: stop at the first)")
    a.add_argument("--store", action="store_true",
                   help='finish with 0x1010:01 = "save" so the values survive a restart (only if none was refused)')
    actions.add_parser("store", help='save the parameters in the node: 0x1010:01 = "save"')
    actions.add_parser("restore", help='restore the defaults: 0x1011:01 = "load" (active after the next reset)')
    return p


def run(args) -> int:
    """Carry out the parsed ``hil sdo`` command; returns the exit code."""
    try:
        return _ACTIONS[args.sdo_action](_Context.from_args(args), args)
    except CommandError as exc:
        _err(str(exc))
        return exc.code
    except SdoAbortedError as exc:       # a refusal no action expected (they report their own)
        _err(str(exc))
        return 1


def _err(text: str) -> None:
    print(f"hil sdo: {text}", file=sys.stderr)


# ---- one node ----

@dataclass
class _Context:
    """What every action needs: the bus spec, the EDS model, the node; the bus opens on first use."""
    spec: BusSpec
    od: OdModel
    node: int
    timeout: float
    block: bool
    _bus: can.BusABC | None = None
    _client: SdoClient | None = field(default=None, repr=False)

    @classmethod
    def from_args(cls, args) -> "_Context":
        try:
            spec = BusSpec.parse(args.bus)
        except BusSpecError as exc:
            raise UsageError(str(exc)) from None
        try:
            od = OdModel.from_eds(args.eds)
        except OdError as exc:
            raise UsageError(str(exc)) from None
        return cls(spec, od, args.node, args.timeout, args.block)

    def find(self, text: str) -> Entry:
        try:
            return self.od.find(text)
        except OdLookupError as exc:
            near = nearest_names(self.od, text)
            raise UsageError(str(exc) + (f"; did you mean {', '.join(repr(n) for n in near)}?" if near else "")) \
                from None

    def entry(self, index: int, sub: int) -> Entry:
        try:
            return self.od.entry(index, sub)
        except OdLookupError as exc:
            raise UsageError(str(exc)) from None

    @property
    def client(self) -> SdoClient:
        if self._client is None:
            try:
                self._bus = open_bus(self.spec)
            except BusSpecError as exc:
                raise CommandError(str(exc)) from None
            self._client = SdoClient(BusFrameIO(self._bus), self.node, self.timeout, self.od)
        return self._client

    def close(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = self._client = None

    def read(self, e: Entry):
        """The node's value of ``e``; SdoAbortedError when the node refuses, CommandError when it is silent."""
        data = self._transfer(e, lambda c: c.upload(e.index, e.sub, block=self.block))
        if e.size is not None and len(data) != e.size // 8:
            raise CommandError(f"node {self.node} {_name(e)}: {len(data)} bytes uploaded, "
                               f"{e.type_name} has {e.size // 8} (is {self.od.name} this node's EDS?)")
        return e.decode(data)

    def write(self, e: Entry, value) -> None:
        self._transfer(e, lambda c: c.download(e.index, e.sub, e.encode(value), block=self.block))

    def _transfer(self, e: Entry, fn):
        try:
            return fn(self.client)
        except SdoAbortedError:
            raise
        except SdoTimeoutError:
            raise CommandError(f"node {self.node} {_name(e)}: no SDO answer within {self.timeout:g} s on "
                               f"{self.spec} (is node {self.node} on this bus and powered?)") from None
        except SdoError as exc:
            raise CommandError(str(exc)) from None
        except can.CanError as exc:
            raise CommandError(f"bus {self.spec}: {str(exc).strip() or type(exc).__name__}") from None


def _name(e: Entry) -> str:
    return f"{key_text(e.index, e.sub)} {e.qualname}"


def _refused(node: int, e: Entry, exc: SdoAbortedError) -> str:
    return f"node {node} {_name(e)}: refused: {ab.describe(exc.code)}"


def nearest_names(od: OdModel, text: str, n: int = 3) -> list[str]:
    """EDS names near ``text``: those containing it first, then the closest spellings."""
    names = sorted({e.qualname for e in od} | {o.name for o in od.objects.values() if o.kind == "var"})
    low = {name.lower(): name for name in names}
    t = text.strip().lower()
    hits = [name for name in names if t and t in name.lower()][:n]
    for m in difflib.get_close_matches(t, list(low), n=n, cutoff=0.6):
        if low[m] not in hits:
            hits.append(low[m])
    return hits[:n]


# ---- values: user text in, display text out ----

def parse_value(e: Entry, text: str):
    """A value typed on the command line for entry ``e``, checked against its type and EDS limits;
    UsageError (one line) when it does not fit."""
    dt = e.data_type
    t = text.strip()
    where = f"{_name(e)}: {text!r}"
    if dt in INT_RANGES:
        if dt == BOOLEAN and t.lower() in ("true", "false"):
            value = int(t.lower() == "true")
        else:
            try:
                value = int(t, 0)
            except ValueError:
                kind = "a float" if _is_float(t) else "not a number"
                raise UsageError(f"{where} is {kind}; {e.type_name} takes an integer (decimal or 0x hex)") from None
            bits = (e.size or 0)
            if dt in SIGNED_TYPES and t.lower().lstrip("+").startswith("0x") and INT_RANGES[dt][1] < value < 1 << bits:
                value -= 1 << bits            # hex for a signed type: two's complement, as engineers write it
        lo, hi = INT_RANGES[dt]
        if not lo <= value <= hi:
            raise UsageError(f"{where} does not fit {e.type_name} ({lo}..{hi})")
    elif dt in FLOAT_TYPES:
        try:
            value = float(t)
        except ValueError:
            raise UsageError(f"{where} is not a number; {e.type_name} takes a float") from None
        if math.isnan(value):
            raise UsageError(f"{where}: NaN is not a value a drive can use")
        if dt == REAL32 and math.isfinite(value) and abs(value) > REAL32_MAX:
            raise UsageError(f"{where} does not fit REAL32 (|x| <= {REAL32_MAX:.6g})")
    elif dt in STRING_TYPES:
        value = text
        if dt == VISIBLE_STRING and any(not 0x20 <= ord(c) <= 0x7E for c in value):
            raise UsageError(f"{where}: VISIBLE_STRING takes printable ASCII only")
    else:
        h = t.replace(" ", "").replace(":", "")
        if h.lower().startswith("0x"):
            h = h[2:]
        try:
            value = bytes.fromhex(h)
        except ValueError:
            raise UsageError(f"{where} is not hex bytes; {e.type_name} takes e.g. 0102A0 or '01 02 a0'") from None
    why = e.check_value(value)
    if why == "type":
        raise UsageError(f"{where} does not fit {e.type_name}")
    if why == "low":
        raise UsageError(f"{where} is below the EDS limit {_limit(e, e.low)} ({_limits(e)})")
    if why == "high":
        raise UsageError(f"{where} is above the EDS limit {_limit(e, e.high)} ({_limits(e)})")
    return value


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _limit(e: Entry, v) -> str:
    return real_text(v, e.data_type) if e.data_type in FLOAT_TYPES else str(v)


def _limits(e: Entry) -> str:
    lo = _limit(e, e.low) if e.low is not None else ""
    hi = _limit(e, e.high) if e.high is not None else ""
    return f"{e.type_name} {lo}..{hi}" + (f" {e.unit}" if e.unit else "")


def display(e: Entry, value) -> str:
    """A value as an engineer reads it: integers in decimal (and hex for identifiers, bit fields and codes),
    REAL32 as the shortest float, text in quotes, domains as hex bytes; with the EDS unit."""
    dt = e.data_type
    if dt in INT_RANGES:
        text = str(value)
        if dt == BOOLEAN:
            text += " (true)" if value else " (false)"
        elif hex_view(e):
            text += f" (0x{value & ((1 << e.size) - 1):0{e.size // 4}X})"
    elif dt in FLOAT_TYPES:
        text = real_text(value, dt)
    elif dt in STRING_TYPES:
        text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    else:
        data = bytes(value)
        text = (data.hex(" ").upper() + " " if data else "") + f"({len(data)} bytes)"
    if e.unit and dt not in STRING_TYPES and dt not in BYTES_TYPES:
        text += f" ×{e.unit}" if re.match(r"\d+ ", e.unit) else f" {e.unit}"     # "100 us": a unit of 100 µs
    return text


def _line(e: Entry, text: str, width: int = 0) -> str:
    return f"{key_text(e.index, e.sub)}  {e.qualname:<{width}}  {text}" if width else \
        f"{key_text(e.index, e.sub)} {e.qualname} = {text}"


# ---- actions ----

def _read(ctx: _Context, args) -> int:
    entries = [ctx.find(t) for t in args.objects]      # every name checked before the bus is touched
    width = max(len(e.qualname) for e in entries) if len(entries) > 1 else 0
    failed = 0
    try:
        for e in entries:
            try:
                print(_line(e, display(e, ctx.read(e)), width))
            except SdoAbortedError as exc:
                _err(_refused(ctx.node, e, exc))
                failed += 1
    finally:
        ctx.close()
    return 1 if failed else 0


def _write(ctx: _Context, args) -> int:
    e = ctx.find(args.object)
    value = parse_value(e, args.value)
    try:
        try:
            ctx.write(e, value)
        except SdoAbortedError as exc:
            raise CommandError(_refused(ctx.node, e, exc)) from None
        if e.readable:
            try:
                back = display(e, ctx.read(e))
            except SdoAbortedError as exc:
                back = f"(written; reading back refused: {ab.describe(exc.code)})"
            print(_line(e, back))
        else:
            print(_line(e, display(e, value) + " (written; write-only)"))
    finally:
        ctx.close()
    return 0


def _dump_entries(od: OdModel, everything: bool):
    """Readable entries; without ``everything``, not the const sub-index counts of records and arrays (the
    entries past a count in use, error history and PDO maps, are left out by _dump as it reads the count)."""
    for e in od:
        if not e.readable:
            continue
        info = od.objects[e.index]
        if not everything and info.kind != "var" and e.sub == 0 and e.access == "const":
            continue
        yield e


def _counted(index: int) -> bool:
    """Objects whose sub 0 says how many of the following entries are in use."""
    return index == 0x1003 or 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF


def _dump(ctx: _Context, args) -> int:
    entries = sorted(_dump_entries(ctx.od, args.all), key=lambda e: e.key)
    width = min(max(len(e.qualname) for e in entries), 56)
    shown = refused = 0
    counts: dict[int, int] = {}
    try:
        for e in entries:
            if not args.all and e.sub and e.index in counts and e.sub > counts[e.index]:
                continue
            try:
                value = ctx.read(e)
            except SdoAbortedError as exc:
                print(_line(e, f"! refused: {ab.describe(exc.code)}", width))
                refused += 1
                shown += 1
                continue
            if e.sub == 0 and _counted(e.index) and isinstance(value, int):
                counts[e.index] = value
            print(_line(e, display(e, value), width))
            shown += 1
    finally:
        ctx.close()
    print(f"node {ctx.node}: {shown} objects ({ctx.od.name}), {refused} refused")
    return 0


def _save(ctx: _Context, args) -> int:
    entries = [e for e in ctx.od if e.readable and (args.all or e.storable)]
    values = {}
    missing = []
    try:
        for e in entries:
            try:
                values[e.key] = ctx.read(e)
            except SdoAbortedError as exc:
                missing.append((e, exc))
    finally:
        ctx.close()
    needed = [(e, exc) for e, exc in missing if e.storable]
    for e, exc in missing:
        _err(_refused(ctx.node, e, exc) + ("" if e.storable else " (left out of the DCF)"))
    if needed:
        raise CommandError(f"node {ctx.node}: {len(needed)} parameter(s) could not be read; {args.file} not written")
    try:
        write_dcf(args.file, ctx.od, values, ctx.node, ctx.spec.bitrate, args.name)
    except DcfError as exc:
        raise CommandError(str(exc)) from None
    rate = f"{ctx.spec.bitrate // 1000} kbit/s" if ctx.spec.bitrate else "no Baudrate (the bus spec has no @BITRATE)"
    print(f"node {ctx.node}: {len(values)} values saved to {args.file} ({ctx.od.name}, {rate})")
    return 0


def _store(ctx: _Context, args) -> int:
    return _command(ctx, ctx.entry(0x1010, 1), SAVE, "parameters stored")


def _restore(ctx: _Context, args) -> int:
    return _command(ctx, ctx.entry(0x1011, 1), LOAD,
                    "stored parameters cleared; the defaults come back at the next reset or power-on")


def _command(ctx: _Context, e: Entry, signature: int, done: str) -> int:
    try:
        ctx.write(e, signature)
    except SdoAbortedError as exc:
        raise CommandError(_refused(ctx.node, e, exc)) from None
    finally:
        ctx.close()
    print(f'node {ctx.node}: {done} ({key_text(e.index, e.sub)} = "{struct.pack("<I", signature).decode()}")')
    return 0


# ---- load ----

@dataclass
class _Tally:
    written: int = 0
    skipped: int = 0
    refused: int = 0
    stopped: bool = False


class _Loader:
    """Writes a DCF's plan to the node, counting each DCF value once: written, skipped or refused."""

    def __init__(self, ctx: _Context, dcf: Dcf, values: dict, keep_going: bool):
        self.ctx, self.dcf, self.values, self.keep_going = ctx, dcf, values, keep_going
        self.tally = _Tally()

    def _where(self, v: DcfValue) -> str:
        e = self.ctx.od.entries[v.key]
        return f"{self.dcf.where(v.key)}: {_name(e)} = {v.text}"

    def skip(self, v: DcfValue, why: str) -> None:
        print(f"skipped {self._where(v)}: {why}")
        self.tally.skipped += 1

    def write(self, key, value, v: DcfValue | None, purpose: str = "") -> bool:
        """One download; a refusal is reported (with file:line for a DCF value) and counted."""
        e = self.ctx.od.entries[key]
        try:
            self.ctx.write(e, value)
        except SdoAbortedError as exc:
            if v is not None:
                _err(f"{self._where(v)}: refused by node {self.ctx.node}: {ab.describe(exc.code)}")
                self.tally.refused += 1
            else:
                _err(f"node {self.ctx.node} {_name(e)}: cannot {purpose}: {ab.describe(exc.code)}")
            return False
        if v is not None:
            self.tally.written += 1
        return True

    def failed(self) -> None:
        if not self.keep_going:
            self.tally.stopped = True

    def value(self, v: DcfValue) -> None:
        value = self.values[v.key]
        e = self.ctx.od.entries[v.key]
        if not e.writable:
            # a record of the node (save --all): only a value other than the node's asks for a change, which
            # the node then refuses with its own abort code
            try:
                same = self.ctx.read(e) == e.decode(e.encode(value))
            except SdoAbortedError:
                same = False
            if same:
                return self.skip(v, f"{e.access}: the node has this value")
        if v.key == (EMCY_COB_ID, 0) and not value & INVALID:
            # a valid EMCY COB-ID changes only through an invalid one (CiA 301, object 0x1014)
            try:
                cur = self.ctx.read(self.ctx.od.entries[v.key])
            except SdoAbortedError:
                cur = INVALID          # unknown: write it plainly, the node judges
            if not cur & INVALID and (cur ^ value) & 0x7FF:
                if not self.write(v.key, value | INVALID, None, "invalidate the EMCY COB-ID first"):
                    self.skip(v, "the old EMCY COB-ID could not be made invalid")
                    return self.failed()
        if not self.write(v.key, value, v):
            self.failed()

    def pdo(self, g: PdoGroup) -> None:
        """CiA 301's procedure: disable (COB-ID bit 31) → communication subs → mapping sub 0 = 0 → entries →
        sub 0 = n → enable. A PDO whose configuration was refused in part is left disabled."""
        od = self.ctx.od
        comm, mapi = g.comm_index, g.map_index
        cob_v, count_v = g.comm.get(1), g.mapping.get(0)
        pending = list(g.comm.values()) + list(g.mapping.values())
        for v in [v for v in pending if not od.entries[v.key].writable]:    # sub 0 counts: not configuration
            pending.remove(v)
            self.value(v)
            if self.tally.stopped:
                for rest in pending:
                    self.skip(rest, "not written: load stopped")
                return
        if not pending:
            return
        try:
            final = self.values[cob_v.key] if cob_v else self.ctx.read(od.entries[(comm, 1)])
            count = (self.values[count_v.key] if count_v else self.ctx.read(od.entries[(mapi, 0)])) \
                if g.mapping else None
        except SdoAbortedError as exc:
            _err(f"node {self.ctx.node} {g.name}: cannot read its configuration: {ab.describe(exc.code)}")
            for v in pending:
                self.skip(v, f"not written: {g.name} could not be read")
            return self.failed()
        enable = not final & INVALID
        steps = [((comm, 1), final | INVALID, None if enable else cob_v, f"disable {g.name}")]
        steps += [((comm, s), self.values[v.key], v, "") for s, v in g.comm.items() if s != 1 and v in pending]
        if g.mapping:
            steps.append(((mapi, 0), 0, None, f"clear the {g.name} mapping"))
            steps += [((mapi, s), self.values[v.key], v, "") for s, v in g.mapping.items() if s != 0 and v in pending]
            steps.append(((mapi, 0), count, count_v, f"set the {g.name} mapping count"))
        if enable:
            steps.append(((comm, 1), final, cob_v, f"enable {g.name}"))
        ok = True
        for i, (key, value, v, purpose) in enumerate(steps):
            if self.tally.stopped or (enable and i == len(steps) - 1 and not ok):
                why = "load stopped" if self.tally.stopped else f"{g.name} is left disabled"
                for rest in pending:
                    self.skip(rest, f"not written: {why}")
                break
            if v is not None:
                pending.remove(v)
            if not self.write(key, value, v, purpose):
                ok = False
                self.failed()
                if i == 0:             # still as it was: none of it may change
                    for rest in pending:
                        self.skip(rest, f"not written: {g.name} could not be disabled")
                    return
        if not ok and enable:
            _err(f"node {self.ctx.node} {g.name}: left disabled (COB-ID bit 31 set) after the refusal above")


def _load(ctx: _Context, args) -> int:
    store = ctx.entry(0x1010, 1) if args.store else None
    try:
        dcf = read_dcf(args.file, ctx.od)
        values = dcf.values_for(ctx.node)
    except DcfError as exc:
        raise CommandError(str(exc)) from None
    plan = load_plan(dcf, ctx.od)
    if dcf.node_id is not None and dcf.node_id != ctx.node:
        print(f"note: {args.file} is for node {dcf.node_id}; loading into node {ctx.node} "
              f"($NODEID values follow node {ctx.node})")
    loader = _Loader(ctx, dcf, values, args.keep_going)
    t = loader.tally
    for v, why in plan.skipped:
        loader.skip(v, why)
    try:
        for step in plan.steps:
            if t.stopped:
                for v in (list(step.comm.values()) + list(step.mapping.values()) if isinstance(step, PdoGroup)
                          else [step]):
                    loader.skip(v, "load stopped")
                continue
            if isinstance(step, PdoGroup):
                loader.pdo(step)
            else:
                loader.value(step)
        stored, store_failed = "", False
        if store is not None:
            if t.refused or t.stopped:
                stored = "; not stored (entries were refused)"
            else:
                try:
                    ctx.write(store, SAVE)
                    stored = '; stored (0x1010:01 = "save")'
                except SdoAbortedError as exc:
                    _err(_refused(ctx.node, store, exc))
                    stored, store_failed = "; storing refused", True
    except CommandError:
        print(f"node {ctx.node}: load of {args.file} broken off: {t.written} written, {t.skipped} skipped, "
              f"{t.refused} refused, the rest not written")
        raise
    finally:
        ctx.close()
    stop = " (stopped at the first refusal; --keep-going writes the rest)" if t.stopped else ""
    print(f"node {ctx.node}: {args.file}: {t.written} written, {t.skipped} skipped, {t.refused} refused{stored}{stop}")
    return 1 if t.refused or store_failed else 0


_ACTIONS = {"read": _read, "write": _write, "dump": _dump, "save": _save, "load": _load, "store": _store,
            "restore": _restore}
