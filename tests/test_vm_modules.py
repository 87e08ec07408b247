"""Module load order for the vcan VM, from modules.dep text; without booting anything."""
from __future__ import annotations

import gzip
import lzma
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

from vm import modules  # noqa: E402
from vm.modules import ModuleError  # noqa: E402

# Lines as depmod writes them for Debian 12's 6.1 kernel, shuffled, with unrelated modules around them.
SAMPLE = """\
kernel/drivers/net/can/vcan.ko: kernel/drivers/net/can/dev/can-dev.ko
kernel/fs/9p/9p.ko: kernel/net/9p/9pnet.ko kernel/fs/fscache/fscache.ko kernel/fs/netfs/netfs.ko
kernel/drivers/virtio/virtio_pci.ko: kernel/drivers/virtio/virtio_pci_legacy_dev.ko kernel/drivers/virtio/virtio_pci_modern_dev.ko kernel/drivers/virtio/virtio.ko kernel/drivers/virtio/virtio_ring.ko
kernel/net/can/can-bcm.ko: kernel/net/can/can.ko
kernel/drivers/net/can/dev/can-dev.ko:
kernel/fs/fscache/fscache.ko: kernel/fs/netfs/netfs.ko
kernel/net/9p/9pnet_virtio.ko: kernel/net/9p/9pnet.ko kernel/drivers/virtio/virtio.ko kernel/drivers/virtio/virtio_ring.ko
kernel/drivers/virtio/virtio_pci_modern_dev.ko:
kernel/net/can/can-raw.ko: kernel/net/can/can.ko
kernel/drivers/virtio/virtio.ko: kernel/drivers/virtio/virtio_ring.ko
kernel/net/9p/9pnet.ko:
kernel/drivers/virtio/virtio_pci_legacy_dev.ko:
kernel/net/can/can.ko:
kernel/fs/netfs/netfs.ko:
kernel/drivers/virtio/virtio_ring.ko:
kernel/drivers/net/can/vxcan.ko: kernel/drivers/net/can/dev/can-dev.ko
kernel/sound/core/snd.ko: kernel/sound/soundcore.ko
kernel/sound/soundcore.ko:
"""


def _closure(deps: dict[str, tuple[str, ...]], wanted) -> set[str]:
    need, grow = set(wanted), True
    while grow:
        more = {d for m in need for d in deps[m]} - need
        grow, need = bool(more), need | more
    return need


def test_order_holds_every_wanted_module_and_its_dependencies_each_after_what_it_needs():
    table = modules.parse_modules_dep(SAMPLE)
    order = modules.load_order(table)
    assert len(order) == len(set(order))
    assert set(order) == _closure(table.deps, modules.WANTED)
    assert {"snd", "soundcore", "vxcan"}.isdisjoint(order)
    position = {name: i for i, name in enumerate(order)}
    for name in order:
        for dep in table.deps[name]:
            assert position[dep] < position[name], f"{dep} must be inserted before {name}"
    # the one insmod has been seen to fail on: virtio needs virtio_ring's symbols
    assert position["virtio_ring"] < position["virtio"] < position["virtio_pci"]
    assert order[-1] == "vcan"


def test_names_treat_dash_and_underscore_alike_and_lose_their_suffix():
    assert modules.module_name("kernel/net/can/can-raw.ko") == "can_raw"
    assert modules.module_name("kernel/net/can/can-raw.ko.xz") == "can_raw"
    assert modules.module_name("9pnet_virtio.ko.zst") == "9pnet_virtio"
    table = modules.parse_modules_dep(SAMPLE)
    assert modules.load_order(table, ("can-raw",)) == ["can", "can_raw"]


def test_a_module_this_kernel_lacks_is_named():
    without_vcan = "".join(line + "\n" for line in SAMPLE.splitlines() if not line.startswith("kernel/drivers/net/can/vcan"))
    table = modules.parse_modules_dep(without_vcan)
    with pytest.raises(ModuleError, match="'vcan'"):
        modules.load_order(table)


def test_a_missing_dependency_names_who_needs_it():
    table = modules.parse_modules_dep("kernel/a.ko: kernel/b.ko\n")
    with pytest.raises(ModuleError, match=r"'b' \(needed by a\)"):
        modules.load_order(table, ("a",))


def test_compiled_in_modules_need_no_insmod():
    text = "\n".join(line for line in SAMPLE.splitlines() if "can-bcm" not in line)
    table = modules.parse_modules_dep(text, builtin_text="kernel/net/can/can-bcm.ko\n")
    order = modules.load_order(table)
    assert "can_bcm" not in order and "can_raw" in order


def test_a_cycle_and_a_garbled_line_are_reported():
    with pytest.raises(ModuleError, match="cycle"):
        modules.load_order(modules.parse_modules_dep("a.ko: b.ko\nb.ko: a.ko\n"), ("a",))
    with pytest.raises(ModuleError, match="line 2"):
        modules.parse_modules_dep("a.ko:\nthis is not a module line\n")
    with pytest.raises(ModuleError, match="no modules"):
        modules.parse_modules_dep("\n\n")


def _tree(root: Path, text: str) -> Path:
    module_dir = root / "lib" / "modules" / "6.1.0-58-amd64"
    for line in text.splitlines():
        path = module_dir / line.split(":")[0]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\x7fELF" + path.name.encode())
    return module_dir


def test_resolve_finds_the_files_of_an_unpacked_kernel(tmp_path):
    module_dir = _tree(tmp_path, SAMPLE)
    (module_dir / "modules.dep").write_text(SAMPLE)
    chosen = modules.resolve(module_dir)
    assert [name for name, _ in chosen] == modules.load_order(modules.parse_modules_dep(SAMPLE))
    assert dict(chosen)["can_raw"] == module_dir / "kernel/net/can/can-raw.ko"
    assert all(path.is_file() for _, path in chosen)


def test_without_modules_dep_the_known_list_is_used(tmp_path):
    module_dir = _tree(tmp_path, SAMPLE)
    chosen = modules.resolve(module_dir)
    assert [name for name, _ in chosen] == list(modules.FALLBACK_ORDER)
    (module_dir / "kernel/drivers/net/can/vcan.ko").unlink()
    with pytest.raises(ModuleError, match="vcan"):
        modules.resolve(module_dir)


def test_compressed_modules_are_unpacked_for_busybox_insmod(tmp_path):
    payload = b"\x7fELF" + bytes(range(256)) * 4
    (tmp_path / "a.ko.xz").write_bytes(lzma.compress(payload))
    (tmp_path / "b.ko.gz").write_bytes(gzip.compress(payload))
    (tmp_path / "c.ko").write_bytes(payload)
    for name in ("a.ko.xz", "b.ko.gz", "c.ko"):
        assert modules.read_module(tmp_path / name) == payload
