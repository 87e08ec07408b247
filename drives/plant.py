"""The plant: the robot's servo drives (and any other simulated device) on one bus, SYNC-locked to the master.

Time (DESIGN.md §2): each SYNC advances the plant by the communication cycle period (0x1006: the value last
written to, or reset on, any of its nodes: one SYNC, one bus, one period); the drives step their FMUs over it, loaded by the robot's rigid-body dynamics, and answer with their
TPDOs. Before the first SYNC since power-on or NMT reset (or always, with ``clock="wall"``) the plant
free-runs on the wall clock at its cycle period, so an enabled drive still moves for a script that uses SDO
only. Once SYNC-locked it stays locked however long the master pauses, unless ``sync_loss`` asks for the
drives' SYNC-loss monitor (real-time and external-controller use).

Plant time is counted in whole microseconds; frames are stamped with the time of the SYNC they answer
(simulated time in lockstep), or with the wall clock when free-running.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

import robots as robots_pkg
from drives import SERVO_EDS
from drives.axis import AxisModel, axis_models
from drives.device import Device
from drives.od import OdModel
from drives.router import Router
from drives.servo import ServoDrive
from gateway.bus import open_bus
from gateway.protocol import emcy, nmt
from gateway.protocol.abort import SdoAbort

DEFAULT_CYCLE_US = 1000
INERTIA_REFRESH = 4          # cycles between updates of M(q)⁻¹ for the coupling (posture changes slowly)
REST_SPEED = 1e-9            # rad/s: a braked link slower than this is at rest (free-running ticks skip it)


class PlantError(ValueError):
    """A plant that cannot be set up as asked; one line."""


class Plant:
    """Simulated drives of one robot on one bus. A context manager; ``start()`` puts it on the bus."""

    def __init__(self, bus, nodes=range(1, 7), robot="weld6", *, storage: Path | str | None = None,
                 clock: str = "sync", threaded: bool = True, q_start=None, sync_loss: bool = False,
                 fmu_path=None, name: str = "plant"):
        if clock not in ("sync", "wall"):
            raise PlantError(f"plant clock must be 'sync' or 'wall', not {clock!r}")
        self.robot = robots_pkg.load(robot) if isinstance(robot, str) else robot
        nodes = sorted(set(int(n) for n in nodes))
        if not nodes:
            raise PlantError("a plant needs at least one node")
        try:
            self.models: list[AxisModel] = axis_models(self.robot, nodes, q_start)
        except ValueError as exc:
            raise PlantError(str(exc)) from None
        self.name = name
        self.clock_mode = clock
        self.threaded = threaded
        self.sync_loss = sync_loss
        self._bus_spec = bus
        self._owns_bus = not hasattr(bus, "send")
        self.bus = None
        self.router: Router | None = None
        self.axes: dict[int, ServoDrive] = {}
        self.storage = Path(storage) if storage is not None else None
        self._fmu_path = fmu_path
        self.od = OdModel.from_eds(SERVO_EDS)
        self.dyn = self.robot.dynamics()
        n = self.robot.n
        self._q = np.array(self.robot.q_home if q_start is None else q_start, dtype=float)
        self._v = np.zeros(n)
        self._tau_shaft = self.dyn.gravity(self._q).copy()     # the arm starts at rest, held
        self._free = np.zeros(n, dtype=bool)
        self._order: list[ServoDrive] = []
        self._devices: list[Device] = []     # their devices, in the same order
        self._joint_of: list[int] = []
        self.peripherals: list = []          # other devices stepped with the plant (the seam sensor)
        self._cycle_us = 0               # 0x1006 in µs (0: the default period)
        self.time_us = 0
        self.cycles = 0
        self.steps = 0                       # physics steps (cycles minus the free-running ticks at rest)
        self.synced = False
        self._stamp = time.time()
        self._next_tick = 0.0
        self._last_sync_wall = 0.0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self.error: BaseException | None = None

    # ---- life cycle ---------------------------------------------------------------------------------------
    def start(self) -> "Plant":
        self.bus = open_bus(self._bus_spec, wire_clock="sim" if self.clock_mode == "sync" else "wall") \
            if self._owns_bus else self._bus_spec
        self.router = Router(self.bus, on_sync=self._on_sync)
        try:
            for model in self.models:
                storage = self.storage / f"node{model.node_id}.json" if self.storage else None
                if storage:
                    storage.parent.mkdir(parents=True, exist_ok=True)
                dev = Device(self.od, model.node_id, self._transmit, factory=model.factory(), storage=storage,
                             clock=self._plant_time)
                dev.on_write[(0x1006, 0)] = self._check_cycle
                drive = ServoDrive(model, dev, self._fmu_path, cycle=self.cycle)
                self.axes[model.node_id] = drive
                self._order.append(drive)
                self._joint_of.append(model.joint)
                self._free[model.joint] = True
                self.router.add(dev)
            user_nmt = {}
            for drive in self._order:
                user_nmt[drive] = drive.dev.on_nmt
                drive.dev.on_nmt = self._nmt_hook(drive, user_nmt[drive])
            for drive in self._order:
                drive.power_on()
        except Exception:
            self.close()
            raise
        self._held_free = None if self._free.all() else self._free     # the fast path when every joint moves
        self._devices = [drive.dev for drive in self._order]
        self._next_tick = time.monotonic() + self.cycle
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name=f"{self.name}-pump", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._thread = None
        for drive in self._order:
            drive.close()
        self._order.clear()
        self._devices = []
        if self._owns_bus and self.bus is not None:
            self.bus.shutdown()
        self.bus = None

    def __enter__(self) -> "Plant":
        return self.start() if self.bus is None else self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- time ---------------------------------------------------------------------------------------------
    @property
    def cycle(self) -> float:
        """The communication cycle period the plant advances by, s: 0x1006 as last written to (or reset on)
        any node. A master that sets it on the one drive it talks to gets that period, not node 1's."""
        return (self._cycle_us or DEFAULT_CYCLE_US) * 1e-6

    @property
    def time(self) -> float:
        return self.time_us * 1e-6

    @property
    def sync_time(self) -> float:
        """Timestamp of the last SYNC: the master's clock (simulated time in lockstep)."""
        return self._stamp

    def _plant_time(self) -> float:
        return self.time_us * 1e-6

    def _check_cycle(self, value) -> None:
        # the FMUs step in whole internal steps of 50 µs
        if value % 50:
            raise SdoAbort(0x06090030, "the cycle period must be a whole number of 50 µs")
        self._cycle_us = value

    def _transmit(self, cob_id: int, data: bytes) -> None:
        stamp = self._stamp if self.synced and self.clock_mode == "sync" else time.time()
        self.router.sender.send(cob_id, data, stamp)

    # ---- the cycle ----------------------------------------------------------------------------------------
    def _on_sync(self, counter, timestamp) -> None:
        with self._lock:
            if not self.synced:
                self.synced = True
            self._stamp = timestamp or time.time()
            self._last_sync_wall = time.monotonic()
            if self.clock_mode == "sync":
                self._advance()
            devices = self._devices
            for dev in devices:
                dev.send_sync_tpdos(counter)
            for p in self.peripherals:
                p.on_sync(counter, self)
            now = self.time_us * 1e-6
            for dev in devices:
                dev.tick(now)

    def _advance(self, physics: bool = True) -> None:
        """One cycle: the robot's loads into each FMU, step, then each drive's update (``physics=False``:
        the arm is at rest in its brakes, see _resting: only the drives' logic and the clock go on)."""
        us = self._cycle_us or DEFAULT_CYCLE_US       # the period's whole µs (self.cycle is us * 1e-6)
        h = us * 1e-6
        order, joints = self._order, self._joint_of
        if physics:
            q, v = self._q, self._v
            shaft = self._tau_shaft
            tau, m = self.dyn.coupled_loads(q, v, shaft, refresh_inertia=self.steps % INERTIA_REFRESH == 0,
                                            free=self._held_free)
            tau, m = tau.tolist(), m.tolist()
            # each drive steps on its own load (computed above for all), so one loop does load, step, read
            for drive, j in zip(order, joints):
                q[j], v[j], shaft[j] = drive.step_loaded(h, tau[j], m[j])
            self.steps += 1
        self.time_us += us
        self.cycles += 1
        now = self.time_us * 1e-6
        for drive in order:
            drive.update(now)
        for p in self.peripherals:
            p.on_cycle(self)

    def _resting(self) -> bool:
        """Every axis braked (drive function off), nothing pushing, every link still: the arm hangs in its
        brakes exactly as it is, so a free-running tick has nothing to integrate. Skipping those ticks keeps
        a lockstep run independent of how long the plant waited (on the wall clock) for its first SYNC."""
        for drive in self._order:
            if drive.psm.drive_function_enabled or drive.external_torque:
                return False
        return max(abs(x) for x in self._v.tolist()) < REST_SPEED

    def _free_run(self) -> None:
        """Wall-clock ticks where no SYNC drives the plant."""
        if self.synced and self.clock_mode == "sync":
            return
        now = time.monotonic()
        h = self.cycle
        if now < self._next_tick:
            return
        behind = int((now - self._next_tick) / h)
        if behind > 50:                     # a stalled process: do not replay seconds of physics at once
            self._next_tick = now
        with self._lock:
            while now >= self._next_tick:
                self._advance(physics=not self._resting())
                for drive in self._order:
                    drive.dev.tick(self.time)
                self._next_tick += h

    def _check_sync_loss(self) -> None:
        if not (self.sync_loss and self.synced):
            return
        silent = time.monotonic() - self._last_sync_wall
        for drive in self._order:
            factor = drive.dev.values.get((0x2020, 0), 0) or 3
            if silent > factor * self.cycle and drive.fault_code != emcy.SYNC_CONTROLLER \
                    and drive.psm.drive_function_enabled:
                drive.fault(emcy.SYNC_CONTROLLER, f"no SYNC for {silent * 1e3:.1f} ms", self.time)

    def pump(self, timeout: float = 0.0) -> int:
        """Handle what is on the bus (and wall-clock ticks when free-running); for cooperative use."""
        n = self.router.poll(timeout)
        self._free_run()
        if not (self.synced and self.clock_mode == "sync"):
            for drive in self._order:
                drive.dev.tick(self.time)
        return n

    def _run(self) -> None:
        try:
            self.serve_until()
        except BaseException as exc:     # kept for the owner: a dead plant must not go unnoticed
            self.error = exc

    def serve_until(self, done=lambda: False) -> None:
        """Pump the bus (waiting for frames, ticking on the wall clock where no SYNC drives the plant) until
        ``close()`` or ``done()``: the loop of the plant's thread, or of a process that is only the plant."""
        while not self._stop.is_set() and not done():
            if self.synced and self.clock_mode == "sync":
                timeout = 0.02 if not self.sync_loss else min(0.02, self.cycle)
            else:
                timeout = max(0.0, self._next_tick - time.monotonic())
            self.pump(timeout)
            self._check_sync_loss()

    def _nmt_hook(self, drive: ServoDrive, inner):
        def hook(old, new, command):
            if old == nmt.INITIALISING or command in (nmt.RESET_NODE, nmt.RESET_COMMUNICATION):
                self._cycle_us = drive.dev.values.get((0x1006, 0), 0)      # its period came back
            if command == nmt.RESET_NODE or command == nmt.RESET_COMMUNICATION:
                # after a reset the plant waits for SYNC again, free-running meanwhile
                self.synced = False
                self._next_tick = time.monotonic() + self.cycle
            if inner is not None:
                inner(old, new, command)
        return hook

    # ---- what tests and scripts look at -------------------------------------------------------------------
    def axis(self, node: int) -> ServoDrive:
        try:
            return self.axes[node]
        except KeyError:
            raise PlantError(f"node {node} is not in this plant (nodes {sorted(self.axes)})") from None

    @property
    def q(self) -> np.ndarray:
        """True link angles of all joints (rad), joints without a drive held where they started."""
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        return self._v.copy()

    def push(self, node: int, torque: float) -> None:
        """Apply an external link-side torque on a joint (a collision, a hand on the arm), N·m; 0 to end it."""
        self.axis(node).external_torque = float(torque)

    def check(self) -> None:
        """Raise what the plant's thread died of, if it did."""
        if self.error is not None:
            raise RuntimeError(f"plant thread failed: {self.error!r}") from self.error


def serve(bus, nodes=range(1, 7), robot="weld6", **options) -> Plant:
    """A plant on ``bus`` (a bus spec or a python-can bus), started: use it as a context manager.

        with drives.serve("virtual:rig0", nodes=range(1, 7), robot="weld6") as plant:
            ...   # plant.axis(2).link_position, plant.q, plant.axis(3).fault_code
    """
    return Plant(bus, nodes, robot, **options).start()
