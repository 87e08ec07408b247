"""Controller side of the HIL rig: CANopen master, motion, seam tracking, recording.

Kept import-light on purpose: ``drives`` imports ``gateway.bus`` and ``gateway.protocol``,
so nothing heavy may be imported here.
"""
