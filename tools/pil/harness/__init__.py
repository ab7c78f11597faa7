"""PIL run of the generated fixed-point laws on a PIC18 (sdcc + gpsim), bit-exact with gcc.

    python -m tools.pil.harness robots/paper.toml [--out build/pil]   (make pil)

From generated/<robot>/c/manifest.json it renders one harness per function
(templates/pil_harness.c.jinja), builds it with sdcc for the PIC18F4520 and with gcc on
the host, runs the PIC build on gpsim in batch mode, compares every output bit for bit,
records Timer1 cycles per call, builds the firmware/ application for the PIC18F4431 and
writes build/pil/report.json. See tools/pil/README.md.
"""
