"""The extension points stay extension points: no code outside a registry entry asks which
model variant, device or law it runs (docs/architecture.md)."""

import re
from pathlib import Path

from cervixmj import devices, laws, variants

PACKAGE = Path(__file__).resolve().parent.parent / "cervixmj"
ENTRY_FILES = {"variants.py"}  # where model names may be spelled out


def test_no_branch_on_a_model_device_or_law_name():
    names = "|".join(re.escape(n) for n in (*variants.REGISTRY, *devices.REGISTRY, *laws.REGISTRY))
    branch = re.compile(rf"""(==|!=|\bin)\s*\(?\s*["']({names})["']|["']({names})["']\s*(==|!=)""")
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.name in ENTRY_FILES or path.parent.name in ("devices", "laws"):
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if branch.search(line) or "traction_mode" in line:
                found.append(f"{path.relative_to(PACKAGE)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


def test_every_entry_declares_what_the_loop_reads():
    for v in variants.REGISTRY.values():
        assert v.xml.exists() and v.scene_xml.exists()
        assert len(v.arm_suffixes) == len(v.arm_azimuth_deg) and set(v.devices) <= set(devices.REGISTRY)
    for name, d in devices.REGISTRY.items():
        assert d.name == name
    for name, law in laws.REGISTRY.items():
        assert law.name == name
