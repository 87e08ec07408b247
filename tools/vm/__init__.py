"""The pieces of the small qemu VM that gives real SocketCAN (vcan0) where the host kernel has none.

`tools/vcan_vm.py` puts them together; each module holds one concern so that the pure parts (module order,
init script, qemu command line, job script) can be tested on the host without booting anything.
"""
