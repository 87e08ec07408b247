"""The head every test program of the rig tests shares: weld6, the shop's default limits, the 22° torch."""

HEAD = """
program: {name}
robot: weld6
defaults:
  linear:  {{velocity: 250, acceleration: 2000, jerk: 20000}}
  angular: {{velocity: 90, acceleration: 360, jerk: 3600}}
  joint_speed: 50
tools:
  torch22: {{xyz: [56.2, 0, 389.0], rpy: [0, 22, 0]}}
tool: torch22
instructions:
"""


def program(name: str, instructions: str) -> str:
    """A program's text: the shared head, then ``instructions`` (YAML list items, indented two spaces).

    The head ends on line 11, so the first instruction is on line 12."""
    return HEAD.format(name=name) + instructions.lstrip("\n")


# a MOVJ to the start, then a short MOVL at 100 mm/s: ~1.1 s, a run two tests compare in two ways
SHORT_WELD = """
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, -60, 450], rpy: [180, -25, 180]}, speed: 100}
"""
