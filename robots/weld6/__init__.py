"""Data package: the weld6 robot description (weld6.urdf, weld6.yaml)."""
