"""pyruntime: simulate the robot against the generated CasADi twins.

Data flows one way: robots/<r>.toml -> (make derive) -> generated/<r>/{contract.json,
casadi/*.casadi, c/} -> pyruntime.  Nothing here imports SymPy or derive's internals; the
only derive module used is the leaf validator ``derive.robot`` (tomllib only), and the
contract is read through ``wmrio.contract``.  Imports run one way (tests check it):
layout, interfaces, board, world, sensors -> twins -> plant -> sim -> controllers ->
sil.* -> sil_bounds, behaviour -> scenarios -> plots, cli.
"""
