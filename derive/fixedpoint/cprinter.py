"""The C backend's printer: IR ops as typed ``sympy.codegen.ast`` statements, printed by a
``C99CodePrinter`` subclass.

Each IR op becomes a list of statements (``Declaration``, ``Assignment``, or a
``FunctionCall`` of one of wmr_fixed.h's statement macros), built from the IR and kept as
structured data until the printer turns them into text. The expression nodes that SymPy's
own printers cannot give in the exact form the C needs (a sum whose terms keep their IR
order, a C cast, a negation without parentheses) are the small tokens below, each with its
``_print_<Node>`` method.
"""

from __future__ import annotations

from sympy import Integer, Symbol, Tuple
from sympy.codegen.ast import (Assignment, Attribute, CodeBlock, Declaration, Element,
                               FunctionCall, Token, Type, Variable, int16, int32,
                               none, value_const)
from sympy.printing.c import C99CodePrinter

#: ``WMR_TMP``: the storage macro of wmr_fixed.h for locals that live across many statements
wmr_tmp = Attribute("WMR_TMP")

#: the C type of an IR value
CTYPES = {"int16_t": int16, "int32_t": int32}


def c_int(n: int) -> str:
    """An integer literal valid whatever the width of int."""
    n = int(n)
    return str(n) if -32767 <= n <= 32767 else f"INT32_C({n})"


class Cast(Token):
    """``(type)expr``: a C cast (SymPy's codegen has no cast node)."""
    __slots__ = _fields = ("type", "expr")
    _construct_type = Type


class Negate(Token):
    """``-expr``: a C negation, printed without parentheses around the operand."""
    __slots__ = _fields = ("expr",)


class SignedSum(Token):
    """``t0 + t1 - t2 ...``: a C sum in the given term order (each term an expression or a
    ``Negate``); SymPy's ``Add`` would reorder the terms, and the order is what proves
    every partial sum in range."""
    __slots__ = _fields = ("terms",)
    _construct_terms = staticmethod(lambda ts: Tuple(*ts))


def call(name: str, *args) -> FunctionCall:
    """A call of a wmr_fixed.h helper (function or macro); ints become SymPy Integers."""
    return FunctionCall(name, [Integer(a) if isinstance(a, int) else a for a in args])


def declare(name: str, ctype: str, value=None, const: bool = False) -> Declaration:
    """``[const] type name [= value]``."""
    attrs = [value_const] if const else []
    if value is None:
        return Declaration(Variable(Symbol(name), type=CTYPES[ctype], attrs=attrs))
    return Declaration(Variable(Symbol(name), type=CTYPES[ctype], attrs=attrs, value=value))


def assign(lhs, rhs) -> Assignment:
    """``lhs = rhs`` (lhs a name or an Element)."""
    return Assignment(Symbol(lhs) if isinstance(lhs, str) else lhs, rhs)


def element(arg: str, index: int) -> Element:
    """``arg[index]``."""
    return Element(arg, [Integer(index)])


class WmrCPrinter(C99CodePrinter):
    """C99 printer of the generated laws' statements (one statement per line, ``;`` added
    by ``statement``)."""

    def _print_Integer(self, expr):
        # literals beyond +-32767 are INT32_C(...): valid whatever the width of int
        return c_int(int(expr))

    def _print_Cast(self, expr):
        # a sum is parenthesised so the cast applies to all of it
        inner = self._print(expr.expr)
        if isinstance(expr.expr, SignedSum):
            inner = f"({inner})"
        return f"({self._print(expr.type)}){inner}"

    def _print_Negate(self, expr):
        # every negated operand is a name, a literal or a call: no parentheses needed
        return "-" + self._print(expr.expr)

    def _print_SignedSum(self, expr):
        # terms in their IR order (partial sums proven in range in that order)
        first, *rest = expr.terms
        out = self._print(first)
        for t in rest:
            if isinstance(t, Negate):
                out += " - " + self._print(t.expr)
            else:
                out += " + " + self._print(t)
        return out

    def _print_Declaration(self, decl):
        # `WMR_TMP type name`: the storage macro first, as a C storage-class specifier goes
        var = decl.variable
        if wmr_tmp in var.attrs:
            if var.value != none:
                raise NotImplementedError("a WMR_TMP declaration is printed without a value")
            return f"WMR_TMP {self._print(var.type)} {self._print(var.symbol)}"
        return super()._print_Declaration(decl)

    def _print_Element(self, expr):
        # an array argument's element: arg[i] (no strides or offsets in the IR)
        return f"{self._print(expr.symbol)}[{', '.join(self._print(i) for i in expr.indices)}]"

    def _print_FunctionCall(self, expr):
        # wmr_fixed.h's helpers: names as they are, arguments printed by this printer
        return f"{expr.name}({', '.join(self._print(a) for a in expr.function_args)})"

    def _print_CodeBlock(self, expr):
        return "\n".join(self.statement(s) for s in expr.args)

    def _print_Variable(self, expr):
        return self._print(expr.symbol)

    def _refuse(self, expr):
        # SymPy arithmetic would print in C's int arithmetic (reordered, promoted to a
        # 16-bit int on sdcc): every operation of the laws is an IR op, a helper call or a
        # SignedSum, whose ranges the generator proved
        raise NotImplementedError(f"WmrCPrinter prints no SymPy {type(expr).__name__}: build "
                                  "it from IR ops (SignedSum, Negate, Cast, wmr_fixed.h calls)")

    _print_Float = _print_Rational = _print_Add = _print_Mul = _print_Pow = _refuse

    def emptyPrinter(self, expr):
        raise NotImplementedError(f"WmrCPrinter cannot print {type(expr).__name__}: add a "
                                  f"_print_{type(expr).__name__} method to "
                                  "derive/fixedpoint/cprinter.py")

    def statement(self, node) -> str:
        """One C statement with its ``;``."""
        if isinstance(node, Assignment):
            return f"{self._print(node.lhs)} = {self._print(node.rhs)};"
        if isinstance(node, (Declaration, FunctionCall)):
            return self._print(node) + ";"
        raise NotImplementedError(f"not a statement: {type(node).__name__}")


def print_statements(nodes) -> list[str]:
    """The C lines of a list of statements."""
    p = WmrCPrinter()
    return [p.statement(s) for s in nodes]
