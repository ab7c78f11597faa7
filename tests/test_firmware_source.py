"""Firmware source rules: no float, no malloc, no libm, stdint types only."""

import re
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "firmware" / "src"


def code(p: Path) -> str:
    text = p.read_text()
    return re.sub(r"/\*.*?\*/|//[^\n]*", "", text, flags=re.S)  # comments may say "float"


def test_no_float_no_malloc_no_libm():
    files = sorted(SRC.glob("*.[ch]"))
    assert files
    for p in files:
        c = code(p)
        for bad in (r"\bfloat\b", r"\bdouble\b", r"\bmalloc\b", r"\bfree\s*\(", r"<math\.h>", r"\b\d+\.\d*[fF]?\b"):
            assert not re.search(bad, c), f"{p.name}: {bad}"


def test_no_bare_int_in_product_code():
    """int is 16 bits on sdcc: the product code spells its widths (except shift counts)."""
    for p in sorted(SRC.glob("*.[ch]")):
        if p.name.startswith(("hal_host", "fw_host")):
            continue
        for line in code(p).splitlines():
            if re.search(r"\b(unsigned|long|short)\b|\bint\b(?!\s+s\b)", line):
                assert "int s)" in line, f"{p.name}: {line.strip()}"
