"""pyruntime: simulate the robot against the generated CasADi twins.

Data flows one way: robots/<r>.toml -> (make derive) -> generated/<r>/casadi/*.casadi
-> pyruntime.  Nothing here imports SymPy or derive's internals; the only derive module
used is the leaf validator ``derive.robot`` (tomllib only).
"""

from pyruntime.twins import Twins, GeneratedMissingError, load_twins  # noqa: F401
