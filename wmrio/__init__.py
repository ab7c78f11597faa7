"""What every stage shares about generated/: the contract and manifest reader, and the
file writer every renderer uses. Standard library only (and jinja2 for rendering), so
pyruntime, the firmware's generator, the PIL harness and the host tools import it
without SymPy or CasADi.

    derive (writes)  --generated/<robot>/contract.json, c/manifest.json-->  wmrio.contract (reads)
"""
