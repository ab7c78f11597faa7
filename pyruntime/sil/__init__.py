"""SIL (``--controller c``): the generated fixed-point C laws in closed loop with the float
CasADi plant. ``build`` renders and compiles the C loop, ``runner`` drives it through
ctypes, ``controller`` is the ``Controller`` the scenarios run. See pyruntime/README.md."""
