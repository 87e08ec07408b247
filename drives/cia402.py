"""The CiA 402 power state machine of one drive: transitions 0–16, option codes, fault reset on the edge.

Pure logic, no bus and no physics: the drive feeds it controlwords and faults and carries out what it asks
(``stop``: which ramp to stop on, and which state follows standstill). Transition numbers are those of
CiA 402-2 figure "Finite state automaton".
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

from gateway.protocol.cia402 import CW_FAULT_RESET, STATE_BITS, SW_VOLTAGE_ENABLED, Command, State, decode_command


class Ramp(enum.Enum):
    """How the motion is brought to rest before the drive function is disabled."""
    NONE = "disable drive function"    # torque off at once, the brake falls in
    SLOW_DOWN = "slow down ramp"       # 0x6084 profile deceleration
    QUICK_STOP = "quick stop ramp"     # 0x6085 quick stop deceleration
    CURRENT_LIMIT = "current limit"    # decelerate at the torque limit
    VOLTAGE_LIMIT = "voltage limit"    # modelled as current limit: no separate voltage loop here


_RAMPS = (Ramp.NONE, Ramp.SLOW_DOWN, Ramp.QUICK_STOP, Ramp.CURRENT_LIMIT, Ramp.VOLTAGE_LIMIT)


@dataclass(frozen=True)
class Options:
    """The option codes 0x605A–0x605E, as the drive read them when a transition started."""
    quick_stop: int = 2         # 0x605A: 0..8
    shutdown: int = 0           # 0x605B: 0 disable drive function, 1 slow down then disable
    disable_operation: int = 1  # 0x605C: 0 disable drive function, 1 slow down then disable
    fault_reaction: int = 2     # 0x605E: 0..4

    def quick_stop_ramp(self) -> Ramp:
        code = self.quick_stop
        return Ramp.NONE if code == 0 else _RAMPS[(code - 1) % 4 + 1]

    def quick_stop_stays(self) -> bool:
        """Codes 5–8 stay in QUICK STOP ACTIVE after standstill; 0–4 go on to SWITCH ON DISABLED."""
        return self.quick_stop >= 5


@dataclass
class Stop:
    """A stop in progress: the ramp, the state that follows standstill, and the transition it completes."""
    ramp: Ramp
    then: State
    transition: int


class PowerStateMachine:
    """State of one drive's device control. ``stop`` is not None while the drive must bring the axis to rest."""

    def __init__(self) -> None:
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.stop: Stop | None = None
        self.fault_active = False        # a fault cause the drive has not cleared yet
        self._last_cw = 0
        self.log: list[tuple[int, State]] = []   # (transition, new state), for tests and the run record

    # -- what the drive reads -------------------------------------------------------------------------------
    @property
    def drive_function_enabled(self) -> bool:
        """Torque on: following the mode, ramping to rest for a stop, or holding in QUICK STOP ACTIVE."""
        return self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)

    @property
    def follows_command(self) -> bool:
        """The mode's set-points are applied (no stop pending)."""
        return self.state is State.OPERATION_ENABLED and self.stop is None

    def statusword_bits(self) -> int:
        """State bits (bit 5 included where the state defines it) and bit 4, voltage enabled."""
        bits = STATE_BITS[self.state]
        if self.state not in (State.NOT_READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED):
            bits |= SW_VOLTAGE_ENABLED
        return bits

    # -- what the drive tells it ----------------------------------------------------------------------------
    def power_on(self) -> None:
        """Transitions 0 and 1: self-test done, high voltage may be switched on."""
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.stop = None
        self.fault_active = False
        self._last_cw = 0
        self._go(0, State.NOT_READY_TO_SWITCH_ON)
        self._go(1, State.SWITCH_ON_DISABLED)

    def controlword(self, cw: int, options: Options) -> None:
        rising_reset = bool(cw & CW_FAULT_RESET) and not (self._last_cw & CW_FAULT_RESET)
        self._last_cw = cw
        s = self.state
        if s is State.FAULT:
            if rising_reset and not self.fault_active:
                self._go(15, State.SWITCH_ON_DISABLED)
            return
        if s in (State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
            return
        cmd = decode_command(cw)
        if cw & CW_FAULT_RESET:
            return      # bit 7 set outside FAULT: the device-control bits are not evaluated meanwhile
        if s is State.SWITCH_ON_DISABLED:
            if cmd is Command.SHUTDOWN:
                self._go(2, State.READY_TO_SWITCH_ON)
        elif s is State.READY_TO_SWITCH_ON:
            if cmd is Command.SWITCH_ON:
                self._go(3, State.SWITCHED_ON)
            elif cmd is Command.ENABLE_OPERATION:      # "switch on + enable operation": 3 then 4
                self._go(3, State.SWITCHED_ON)
                self._go(4, State.OPERATION_ENABLED)
            elif cmd in (Command.DISABLE_VOLTAGE, Command.QUICK_STOP):
                self._go(7, State.SWITCH_ON_DISABLED)
        elif s is State.SWITCHED_ON:
            if cmd is Command.ENABLE_OPERATION:
                self._go(4, State.OPERATION_ENABLED)
            elif cmd is Command.SHUTDOWN:
                self._go(6, State.READY_TO_SWITCH_ON)
            elif cmd in (Command.DISABLE_VOLTAGE, Command.QUICK_STOP):
                self._go(10, State.SWITCH_ON_DISABLED)
        elif s is State.OPERATION_ENABLED:
            if self.stop is not None:
                return                                  # a slow-down for 5/8 is under way; let it finish
            if cmd in (Command.SWITCH_ON, Command.DISABLE_OPERATION):     # 0x07: the same bits, here "disable"
                self._stop_then(5, State.SWITCHED_ON, Ramp.SLOW_DOWN if options.disable_operation else Ramp.NONE)
            elif cmd is Command.SHUTDOWN:
                self._stop_then(8, State.READY_TO_SWITCH_ON, Ramp.SLOW_DOWN if options.shutdown else Ramp.NONE)
            elif cmd is Command.DISABLE_VOLTAGE:
                self._stop_then(9, State.SWITCH_ON_DISABLED, Ramp.NONE)
            elif cmd is Command.QUICK_STOP:
                self._go(11, State.QUICK_STOP_ACTIVE)
                then = State.QUICK_STOP_ACTIVE if options.quick_stop_stays() else State.SWITCH_ON_DISABLED
                self.stop = Stop(options.quick_stop_ramp(), then, 12 if then is State.SWITCH_ON_DISABLED else 0)
                if self.stop.ramp is Ramp.NONE:
                    self.standstill()
        elif s is State.QUICK_STOP_ACTIVE:
            if cmd is Command.DISABLE_VOLTAGE:
                self.stop = None
                self._go(12, State.SWITCH_ON_DISABLED)
            elif cmd is Command.ENABLE_OPERATION and options.quick_stop_stays() and self.stop is None:
                self._go(16, State.OPERATION_ENABLED)

    def fault(self, options: Options) -> bool:
        """Transition 13. Returns False if the drive was already in a fault state."""
        self.fault_active = True
        if self.state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            return False
        moving = self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
        self._go(13, State.FAULT_REACTION_ACTIVE)
        ramp = _RAMPS[options.fault_reaction] if 0 <= options.fault_reaction < len(_RAMPS) else Ramp.NONE
        self.stop = Stop(ramp if moving else Ramp.NONE, State.FAULT, 14)
        if self.stop.ramp is Ramp.NONE:
            self.standstill()
        return True

    def clear_fault_cause(self) -> None:
        self.fault_active = False

    def standstill(self) -> None:
        """The drive has brought the axis to rest (or had nothing to ramp): complete the pending transition."""
        stop, self.stop = self.stop, None
        if stop is None:
            return
        if stop.then is State.QUICK_STOP_ACTIVE:
            return                                      # codes 5–8: stay, holding position
        self._go(stop.transition, stop.then)

    # -- internals ------------------------------------------------------------------------------------------
    def _stop_then(self, transition: int, then: State, ramp: Ramp) -> None:
        self.stop = Stop(ramp, then, transition)
        if ramp is Ramp.NONE:
            self.standstill()

    def _go(self, transition: int, state: State) -> None:
        self.state = state
        self.log.append((transition, state))
