"""Putting plant, controller and recorder on one bus: the main job behind `hil run`.

One run: a weld program on a robot, the drives (on the virtual bus forked into a process of their own on the
second core, or in this process, cooperatively pumped; in their own process on a real SocketCAN bus; or someone
else's), the master streaming CSP set-points with model-based feed-forward, optionally a seam sensor on the bus
and the tracker closing the loop, everything the master's side sent and received recorded into a run folder.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import robots as robots_pkg
from gateway.bus import BusSpec, open_bus
from gateway.faults import Collide, Collisions, Drop, FaultyBus
from gateway.faults import parse as parse_fault
from gateway.feedforward import FeedForward
from gateway.master import Master, MasterConfig, MasterError
from gateway.motion import RUN_PROGRAM, load_program
from gateway.plant_fork import ForkedPlant
from gateway.protocol.cia402 import Mode


# A plant in its own process: bounds for one that hangs, not for speed (a VM starts it ~35x slower than a host)
PLANT_START_TIMEOUT = 300.0     # s, until `hil drives` says it serves
PLANT_STOP_TIMEOUT = 60.0       # s, from SIGTERM to its exit


class RigError(RuntimeError):
    """A run that cannot start or go on; one line."""


def plant_mode(asked: str, spec: BusSpec) -> str:
    """Where a run's plant goes: "fork" (the virtual bus: built here, served by a forked child over a process
    link), "inprocess", "process" (`hil drives` on a shared bus) or "none". "auto" forks where that can help (fork
    exists and this process may use two cores), else keeps the plant in this process."""
    virtual = spec.interface == "virtual"
    if asked == "auto":
        if not virtual:
            return "process"
        return "fork" if _can_fork() else "inprocess"
    if asked == "process" and virtual:
        if not hasattr(os, "fork"):
            raise RigError("plant process: a virtual bus's plant is forked, and this system has no fork "
                           "(use --plant inprocess)")
        return "fork"
    if asked not in ("inprocess", "process", "none"):
        raise RigError(f"plant {asked!r}: expected auto, inprocess, process or none")
    return asked


def _can_fork() -> bool:
    if not hasattr(os, "fork"):
        return False
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:
        return (os.cpu_count() or 1) >= 2


@dataclass(frozen=True)
class RunOptions:
    program: Path = RUN_PROGRAM
    robot: str | None = None            # None: the program's robot
    bag: Path | None = None             # seam recording; None: no sensor on the bus
    bag_topic: str | None = None        # the recording's seam or laser-profile topic, where it has several
    bus: str = "virtual:rig0"
    cycle: float = 1e-3
    realtime: bool = False
    out: Path | None = None             # run folder; None: runs/<program>-<time>
    plant: str = "auto"                 # "auto": own process (virtual: forked, see plant_mode); "inprocess"; "none"
    tracking: str = "queue"             # "queue" | "naive" | "off"
    sync: str = "path"                  # MotionRunner sync mode
    feedforward: bool = True            # torque feed-forward and gear-deflection compensation
    progress: bool = False
    nodes: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    sensor: Path | None = None          # seam sensor description (default: the shipped one)
    extra_cycles: int = 200             # cycles held at rest after the program (settling, last frames)
    faults: tuple[str, ...] = ()        # fault specs (gateway.faults): drop:..., silence:..., collide:...
    log: object = None                  # callable(text) for events
    observer: object = None             # callable(cmd, fb, q_act) every cycle (tests, tools)
    record_process: bool = True         # the record written by a process of its own (the second core)


@dataclass
class RunResult:
    folder: Path | None
    stop_reason: str | None
    cycles: int
    sim_time: float
    wall_time: float                  # s, all of it: boot, the cycles, the report
    summary: dict = field(default_factory=dict)
    cycle_wall_time: float = 0.0      # s, the cycles alone (the program, from the first cycle to the last)

    @property
    def realtime_factor(self) -> float:
        """Simulated time over the wall time of the cycles (boot and report are reported apart)."""
        wall = self.cycle_wall_time or self.wall_time
        return self.sim_time / wall if wall > 0 else math.inf

    @property
    def ok(self) -> bool:
        return self.stop_reason is None


class Rig:
    """One run. ``run()`` does it all; the pieces stay reachable for tests (``plant``, ``master``, ``runner``)."""

    def __init__(self, options: RunOptions):
        self.options = options
        self.program = load_program(options.program)
        name = self.robot_name = options.robot or self.program.robot
        self.robot = robots_pkg.load(name)
        self.spec = BusSpec.parse(options.bus)
        self.plant = None
        self.plant_process: subprocess.Popen | None = None
        self._plant_log: Path | None = None       # the plant process's stdout and stderr
        self._plant_bus = None
        self.master: Master | None = None
        self.runner = None
        self.recorder = None
        self.tracker = None
        self.sensor = None
        self.seam = None              # gateway.tracking.SeamSetup of the recording, when there is one
        self.cycle_wall = self.cycle_sim = 0.0   # wall and simulated time of the program's cycles
        self.log = options.log or (lambda text: None)
        self.events: list[tuple[float, str]] = []

    # ---- set-up -------------------------------------------------------------------------------------------
    def _start_plant(self) -> None:
        opt = self.options
        mode = plant_mode(opt.plant, self.spec)
        faults = [parse_fault(f) for f in opt.faults]
        drops = [f for f in faults if isinstance(f, Drop)]
        collisions = [f for f in faults if isinstance(f, Collide)]
        if mode in ("inprocess", "fork"):
            from drives.plant import Plant
            link = None
            if mode == "fork":
                from gateway import link_bus
                run_end, plant_end = link_bus.pair()
                # in real time a SYNC comes each period: the plant's wait sleeps rather than spin through it
                bus = link = link_bus.LinkBus(plant_end, channel=self.spec.channel,
                                              spin=0.0 if opt.realtime else link_bus.SPIN)
            else:
                bus = self.spec
            if drops:
                inner = link if link is not None else open_bus(self.spec, wire_clock="wall" if opt.realtime else "sim")
                bus = FaultyBus(inner, drops)
            plant = Plant(bus, opt.nodes, self.robot, threaded=opt.realtime and link is None)
            if drops:
                bus.clock = lambda: plant.sync_time if plant.synced else None
                if link is None:
                    self._plant_bus = bus
            if collisions:
                plant.peripherals.append(Collisions(collisions))
            self.plant = plant.start()
            self._attach_sensor()
            if link is not None:
                # built here as an in-process one, then served by a child on the second core
                self.plant = ForkedPlant(plant, link, run_end, channel=self.spec.channel)
        elif faults:
            raise RigError("fault injection needs the plant in this process (a virtual bus)")
        elif mode == "process":
            nodes = ",".join(str(n) for n in opt.nodes)
            # no stored parameters: the same drives as an in-process plant, whatever a commissioning session saved
            cmd = [sys.executable, "-m", "gateway.cli", "drives", "--bus", str(self.spec), "--nodes", nodes,
                   "--robot", self.robot.name, "--storage", ""]
            # its output to a file, not a pipe nobody reads (a full pipe would stall the plant)
            fd, path = tempfile.mkstemp(prefix="hil-plant-", suffix=".log")
            self._plant_log = Path(path)
            with os.fdopen(fd, "w") as out:
                self.plant_process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out,
                                                      stderr=subprocess.STDOUT, text=True)
            self._wait_plant_serving()

    def _wait_plant_serving(self) -> None:
        """Until the plant process says it serves: its drives are on the bus only then, and a master's NMT
        reset before that goes unanswered (importing pinocchio and fmpy takes seconds, far more in a VM)."""
        end = time.monotonic() + PLANT_START_TIMEOUT
        while "serving " not in self._plant_said():
            code = self.plant_process.poll()
            if code is not None:
                raise RigError(f"the plant process (hil drives) ended with exit {code} before serving: "
                               f"{self._plant_last_line()}")
            if time.monotonic() > end:
                raise RigError(f"the plant process did not serve within {PLANT_START_TIMEOUT:g} s "
                               f"({self._plant_last_line()})")
            time.sleep(0.1)

    def _plant_said(self) -> str:
        try:
            return self._plant_log.read_text(errors="replace")
        except OSError:
            return ""

    def _plant_last_line(self) -> str:
        lines = self._plant_said().strip().splitlines()
        return lines[-1].removeprefix("hil: error: ") if lines else "no message"

    def _prepare_tracking(self) -> None:
        """Read the recording and place it in the world along the program (before anything starts: a bad
        recording is refused before the robot moves)."""
        opt = self.options
        if opt.bag is None:
            return
        from gateway.tracking import SeamSetup
        from drives.sensors import DEFAULT_SENSOR
        self.seam = SeamSetup.prepare(self.program, self.robot, Path(opt.bag), opt.sensor or DEFAULT_SENSOR,
                                      q_start=self.robot.q_home, topic=opt.bag_topic)
        for note in self.seam.notes:
            self.log(f"seam recording: {note}")

    def _attach_sensor(self) -> None:
        if self.seam is None:
            return
        from drives.seam_sensor import SeamSensor
        self.sensor = SeamSensor(self.seam.sensor, self.seam.world, self.robot,
                                 tool=self.seam.nominal.tool).attach(self.plant)

    def _stop_plant(self) -> None:
        if self.plant is not None:
            ended_before = isinstance(self.plant, ForkedPlant) and self.plant.exit_code is not None
            code = self.plant.close()
            if code and not ended_before:
                self._event(f"the plant process ended with exit {code}")
            self.plant = None
        if self._plant_bus is not None:
            self._plant_bus.shutdown()
            self._plant_bus = None
        if self.plant_process is not None:
            process = self.plant_process
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)       # `hil drives` stops its drives and exits on SIGTERM
            try:
                code = process.wait(timeout=PLANT_STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                process.kill()
                code = process.wait()
                self._event(f"the plant process did not stop within {PLANT_STOP_TIMEOUT:g} s of SIGTERM: killed")
            else:
                if code != 0:
                    self._event(f"the plant process ended with exit {code}: {self._plant_last_line()}")
            self.plant_process = None
        if self._plant_log is not None:
            self._plant_log.unlink(missing_ok=True)
            self._plant_log = None

    def _event(self, text: str) -> None:
        t = self.master.t if self.master is not None else 0.0
        self.events.append((t, text))
        self.log(text)
        if self.recorder is not None:
            self.recorder.event(t, text)

    # ---- the run ------------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        from gateway.motion import MotionRunner, RunnerOptions
        opt = self.options
        wall0 = time.perf_counter()
        folder = None
        stop_reason = "aborted before the run started"
        try:
            self.runner = MotionRunner(self.robot, self.program, opt.cycle, RunnerOptions(sync=opt.sync))
            self._prepare_tracking()
            # the plant first: a forked plant must not hold the record writer's pipes open
            self._start_plant()
            self._open_recorder()
            if self.recorder is not None:
                self.recorder.wait_ready()           # its refusal (the folder exists, ...) before the bus work
            if self.seam is not None and self.sensor is None:
                self._event("no seam sensor: the plant is not in this process (tracking needs the recording "
                            "where the drives are); running without tracking")
                self.seam = None
            peripherals = (self.seam.sensor.node_id,) if self.seam is not None else ()
            cfg = MasterConfig(nodes=tuple(opt.nodes), cycle=opt.cycle, realtime=opt.realtime,
                               mode=Mode.CYCLIC_SYNC_POSITION, peripherals=peripherals,
                               bitrate=self.spec.bitrate or 1_000_000)
            pump = self.plant.pump if self.plant is not None and not self.plant.threaded else None
            rec = self.recorder
            bus = self.plant.link if isinstance(self.plant, ForkedPlant) else self.spec
            self.master = Master(bus, cfg, robot=self.robot, pump=pump, log=self._event,
                                 tap=rec.can_frame if rec is not None else None,
                                 tap_many=rec.can_frames if rec is not None else None)
            master = self.master
            decoder = None
            if self.seam is not None:
                from gateway.tracking import SeamFrameDecoder
                decoder = SeamFrameDecoder(self.seam.sensor.node_id).listen(master)
            master.boot()
            master.start()
            if self.seam is not None:
                from gateway.tracking import TrackerConfig, sync_sensor_clock
                sync_sensor_clock(master, self.seam.sensor.node_id)
                self.tracker = self.seam.tracker(TrackerConfig(mode=opt.tracking), cycle=opt.cycle)
            self.decoder = decoder
            # the drives take the arm over from the brakes holding its weight (gravity as torque offset)
            hold = self.robot.dynamics().gravity(master.feedback_positions) if opt.feedforward else None
            master.enable(hold_torque=hold)
            loop0 = time.perf_counter()
            t0 = master.t
            stop_reason = self._loop()
            self.cycle_wall = time.perf_counter() - loop0
            self.cycle_sim = master.t - t0
        except MasterError as exc:
            stop_reason = str(exc)
            self._event(f"stop: {stop_reason}")
        finally:
            if isinstance(self.plant, ForkedPlant) and self.plant.poll() is not None:
                self._event(f"the plant process ended with exit {self.plant.exit_code} during the run")
            wall = time.perf_counter() - wall0
            sim = self.master.t if self.master is not None else 0.0
            cycles = self.master.cycles if self.master is not None else 0
            summary = self._summary(stop_reason, sim, wall)
            if self.recorder is not None:
                folder = self.recorder.close(summary)
            if self.master is not None:
                self.master.close()
            self._stop_plant()
        return RunResult(folder, summary.get("stop_reason"), cycles, sim, wall, summary,
                         cycle_wall_time=self.cycle_wall * sim / self.cycle_sim if self.cycle_sim else 0.0)

    def _open_recorder(self) -> None:
        opt = self.options
        if opt.out is None:
            return
        if opt.record_process:
            from gateway.record.writer_process import RecorderProcess
            # a forked plant's process writes the record in its waits; otherwise a writer process of its own
            # (there, the actual TCP's FK is this thread's: it waits for the drives longer than FK takes)
            host = self.plant if isinstance(self.plant, ForkedPlant) else None
            self.recorder = RecorderProcess(Path(opt.out), robot=self.robot_name, nodes=opt.nodes,
                                            channel=self.spec.channel, bitrate=self.spec.bitrate or 1_000_000,
                                            host=host, batch_cycles=20 if host else 50,
                                            fk=self.robot.kinematics().fk if host else None)
            return
        from gateway.record import RunRecorder
        self.recorder = RunRecorder(Path(opt.out), robot=self.robot, nodes=opt.nodes, channel=self.spec.channel,
                                    bitrate=self.spec.bitrate or 1_000_000)

    def _loop(self) -> str | None:
        opt = self.options
        master, runner = self.master, self.runner
        ff = FeedForward(self.robot, torque=opt.feedforward, deflection=opt.feedforward)
        kin = self.robot.kinematics()
        tracker, decoder = self.tracker, self.decoder
        if tracker is not None:
            from gateway.tracking import tcp_from_encoders
            tool_kin = self.robot.with_tool(self.seam.nominal.tool).kinematics()
            stiffness = ff.model.stiffness
        q_enc = master.feedback_positions
        # the arm hangs in its gears: start from where the links are, not where the motors are
        tau = ff.dyn.gravity(q_enc)
        q0 = ff.link_estimate(q_enc, tau)
        if self.plant is not None:
            q0 = self.plant.q
        rec = self.recorder
        if rec is not None:
            from gateway.record import CycleSample
            # a writer process computes the actual TCP itself, off this thread
            kin_act = None if rec.computes_tcp_act else kin
        runner.start(q0)
        if rec is not None and self.seam is not None and self.seam.track.truth is not None:
            rec.seam_truth(self.seam.track.truth.world)
        progress = _Progress(opt.progress)
        forked = self.plant if isinstance(self.plant, ForkedPlant) else None
        state_timeout = master.config.tpdo_timeout
        tail = 0
        moves_seen = 0
        due = None            # the command the drives are to have reached at this cycle's SYNC (sent last cycle)
        cmd = runner.step(tracker.correction() if tracker is not None else None)
        target, tau_ff = ff.compute(cmd.q, cmd.qd, cmd.qdd)
        tau_link = ff.tau
        master.send_setpoints(target, tau_ff)
        if rec is not None:
            # boot, configuration, start and enabling, up to the first SYNC of the program (and its set-points,
            # sent in the enabling's last cycle): counted apart from the cycles of the program
            rec.boot_done()
        while True:
            master.send_sync()                    # the drives take cmd's set-points and step
            if rec is not None:
                rec.spare()
            # the next cycle's command while the drives step this one (in their process, or in cycle_in): it
            # needs the command just sent, not this cycle's feedback (its pose and seam frames come a cycle later);
            # its set-points go out at once, for the next SYNC, so the drives' answer is all that is left to wait for
            correction = None
            if tracker is not None:
                tracker.sent(master.t, cmd)
                correction = tracker.correction()
            nxt = runner.step(correction)
            nxt_target, nxt_tau_ff = ff.compute(nxt.q, nxt.qd, nxt.qdd)
            if not (cmd.done and tail + 1 >= opt.extra_cycles):      # no SYNC follows the last cycle
                master.send_setpoints(nxt_target, nxt_tau_ff)
            fb = master.cycle_in()
            if tracker is not None:
                # the sensor is on the real arm: its pose from the encoders less the model's gear wind-up
                tracker.measured(fb.t, tcp_from_encoders(tool_kin, fb.position, tau_link, stiffness))
                frames = decoder.take()
                tracker.add_frames(frames)
                if rec is not None:
                    for frame in frames:
                        rec.seam_frame(fb.t, frame)
                if tracker.stop_reason and not nxt.stopping and not nxt.done:
                    self._event(f"stop: {tracker.stop_reason}")
                    runner.stop(tracker.stop_reason)
            if master.stopping:
                runner.stop(master.stop_reason)
                master.finish_stop()
                break
            if forked is not None:
                state = forked.state_at(fb.t, 0.0 if opt.realtime else state_timeout)
                q_act = forked.q if state is None else np.array(state.q)
            else:
                q_act = self.plant.q if self.plant is not None else ff.link_estimate(fb.position, fb.torque)
            if opt.observer is not None:
                opt.observer(cmd, fb, q_act)
            if rec is not None:
                # CSP: a target sent before SYNC k is the drive's demand at SYNC k+1: record the command
                # against the state it is due at, so following errors are the drives', not the cycle's delay
                if due is None:          # the first cycle starts at rest where the command is
                    due = (cmd, tau_ff)
                rec.cycle(_sample(fb, due[0], q_act, kin_act, self.plant, master, due[1], CycleSample))
                due = (cmd, tau_ff)
                while moves_seen < len(runner.moves) and not math.isnan(runner.moves[moves_seen].t_end):
                    rec.move(runner.moves[moves_seen])
                    moves_seen += 1
            progress.update(master.t)
            if cmd.done:
                if tail == 0 and cmd.stop_reason is not None:
                    self._event(f"stop: {cmd.stop_reason}")
                tail += 1
                if tail >= opt.extra_cycles:      # held at rest a while: settled, last frames in
                    break
            cmd, target, tau_ff, tau_link = nxt, nxt_target, nxt_tau_ff, ff.tau
        progress.close()
        if rec is not None:
            for move in runner.moves[moves_seen:]:
                rec.move(move)
        if master.stop_reason is not None:
            return master.stop_reason
        master.disable()                          # brakes in, as a cell does at the end of a program
        return cmd.stop_reason

    def _summary(self, stop_reason, sim: float, wall: float) -> dict:
        m = self.master
        out = {"program": str(self.options.program), "robot": self.robot.name, "bus": str(self.spec),
               "cycle": self.options.cycle, "realtime": self.options.realtime,
               "stop_reason": stop_reason, "sim_time": sim, "wall_time": wall,
               "cycles_wall_time": self.cycle_wall, "cycles_sim_time": self.cycle_sim,
               "realtime_factor": self.cycle_sim / self.cycle_wall if self.cycle_wall > 0 else None,
               "events": [(t, text) for t, text in self.events]}
        if m is not None:
            out.update(cycles=m.cycles, late_frames=m.stats.late_frames, missed_cycles=m.stats.missed_cycles,
                       bus_load_nominal=m.bus_load.load_nominal, bus_load_worst=m.bus_load.load_worst,
                       bus_fits=m.bus_load.fits)
            if m.stats.jitter:
                j = np.abs(np.array(m.stats.jitter))
                out["sync_jitter"] = {"median": float(np.median(j)), "p99": float(np.percentile(j, 99)),
                                      "max": float(j.max())}
        return out


def _sample(fb, cmd, q_act, kin, plant, master, tau_ff, CycleSample):
    return CycleSample(
        t=fb.t, q_cmd=cmd.q, q_act=q_act, qd_act=plant.qd if plant is not None else fb.velocity,
        tau_act=fb.torque, statusword=fb.statusword, mode=_CSP_MODES[:len(fb.statusword)],
        following_error=cmd.q - q_act, tcp_cmd=cmd.pose, tcp_act=kin.fk(q_act) if kin is not None else None,
        correction=cmd.correction,
        move=cmd.move, kind=cmd.kind, segment=cmd.segment, path_distance=cmd.path_distance, arc_on=cmd.arc_on,
        late_frames=fb.late, compute_time=master.stats.cycle_compute[-1] if master.stats.cycle_compute else 0.0,
        qd_cmd=cmd.qd, tau_cmd=tau_ff)


_CSP_MODES = (8,) * 64


class _Progress:
    """A tqdm bar over simulated time with the real-time factor, when asked for."""

    def __init__(self, enabled: bool):
        self.bar = None
        self.wall0 = time.perf_counter()
        self.last = 0.0
        if enabled:
            from tqdm import tqdm
            # tqdm puts ", " before the postfix itself; disable=None: no bar when stderr is not a terminal
            # (a log would get every redraw)
            self.bar = tqdm(unit="s sim", bar_format="{desc} {n:.1f} s simulated [{elapsed}{postfix}]",
                            file=sys.stderr, disable=None)

    def update(self, t: float) -> None:
        if self.bar is None or t - self.last < 0.25:
            return
        self.bar.update(t - self.last)
        self.last = t
        wall = time.perf_counter() - self.wall0
        self.bar.set_postfix_str(f"{t / wall:.1f}× real time" if wall > 0 else "")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
