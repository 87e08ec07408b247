"""Tests on real SocketCAN (vcan0), marked `socketcan`: run them with `python tools/socketcan_tests.py`,
which uses vcan0 where the kernel has it and a small VM where it has not."""
