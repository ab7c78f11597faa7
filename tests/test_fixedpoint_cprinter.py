"""The C printer of the fixed-point backend (derive/fixedpoint/cprinter.py): each node prints
as the C the laws need, and what it cannot print is refused with the method to add."""

from __future__ import annotations

import pytest
from sympy import Float, Integer, Symbol
from sympy.codegen.ast import Declaration, Variable, int16, int32

from derive.fixedpoint.cprinter import (Cast, Negate, SignedSum, WmrCPrinter, assign, call,
                                        declare, element, print_statements, wmr_tmp)

x, y = Symbol("x"), Symbol("y")


def test_literals_valid_whatever_the_width_of_int():
    p = WmrCPrinter()
    assert p.doprint(Integer(32767)) == "32767"
    assert p.doprint(Integer(-32767)) == "-32767"
    assert p.doprint(Integer(-32768)) == "INT32_C(-32768)"
    assert p.doprint(Integer(40000)) == "INT32_C(40000)"


def test_types_are_the_stdint_names():
    """C89's printer would map sized types to plain C names; these are <stdint.h>'s."""
    p = WmrCPrinter()
    assert p.doprint(int16) == "int16_t" and p.doprint(int32) == "int32_t"


def test_sum_keeps_its_order_and_casts_bracket_it():
    s = SignedSum([y, Negate(x), Integer(3)])
    assert WmrCPrinter().doprint(s) == "y - x + 3"
    assert WmrCPrinter().doprint(Cast(int16, s)) == "(int16_t)(y - x + 3)"
    assert WmrCPrinter().doprint(Cast(int16, Negate(x))) == "(int16_t)-x"
    assert WmrCPrinter().doprint(Cast(int32, call("WMR_RSHR32", x, 3))) == \
        "(int32_t)WMR_RSHR32(x, 3)"


def test_statements():
    lines = print_statements([
        declare("t1", "int16_t", element("a", 2)),
        call("WMR_CLAMP_IN", Symbol("t1"), -100, 40000),
        declare("t2", "int32_t", SignedSum([Symbol("t1"), Integer(1)]), const=True),
        declare("t3", "int32_t"),
        Declaration(Variable(Symbol("t4"), type=int32, attrs=[wmr_tmp])),
        assign(element("out", 0), Cast(int16, Symbol("t2"))),
        assign("t4", x),
    ])
    assert lines == ["int16_t t1 = a[2];",
                     "WMR_CLAMP_IN(t1, -100, INT32_C(40000));",
                     "const int32_t t2 = t1 + 1;",
                     "int32_t t3;",
                     "WMR_TMP int32_t t4;",
                     "out[0] = (int16_t)t2;",
                     "t4 = x;"]


def test_unsupported_nodes_are_refused():
    with pytest.raises(NotImplementedError, match="no SymPy Float"):
        WmrCPrinter().doprint(Float(1.5))
    with pytest.raises(NotImplementedError, match="no SymPy Add"):
        WmrCPrinter().doprint(x + y)
    with pytest.raises(NotImplementedError, match="no SymPy Mul"):
        WmrCPrinter().doprint(call("f", 2 * x))
    with pytest.raises(NotImplementedError, match="without a value"):
        WmrCPrinter().doprint(Declaration(Variable(x, type=int16, attrs=[wmr_tmp], value=y)))
