"""Syntax trees -> checked :class:`~riskdsl.lang.ir.Model`.

Loads a root file and everything it ``use`` s, resolves every name once, validates ranges,
membership parameters, rule tables and matrices, orders the computations and lowers factors
and matrices to TSK blocks. Every error of every file is collected and raised together.
"""

from __future__ import annotations

import difflib
import errno
import math
import os
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np

from riskdsl.lang import ir, membership
from riskdsl.lang.errors import Diagnostic, RiskCheckError, RiskDslError, Span, did_you_mean, register_source
from riskdsl.lang.parse import no_gc, parse_text
from riskdsl.lang.source import MAX_MODEL_BYTES, SourceError, UndecodableSource, decode_utf8, read_bytes, safe_resolve

__all__ = ["check_context", "check_file", "load_model", "search_box"]

AND_OPS = ir.TNORMS
OR_OPS = ir.SNORMS
DEFUZZ = ir.DEFUZZIFIERS
TSK_DEFUZZ = ("wtaver", "wtsum")
HEDGES = ("not", "very", "somewhat", "extremely", "seldom")
ACTIVATIONS = ("general", "first", "last", "highest", "lowest", "proportional", "threshold")
THRESHOLD_OPS = ("<", "<=", "==", "!=", ">=", ">")
MAMDANI_KEYS = ("implication", "aggregation", "resolution")
MAX_RESOLUTION = 10_000  # C keeps a Mamdani output's set on the stack: 80 KB at most
"""Most points a Mamdani output's range may be sampled at (``resolution``)."""
DEFAULT_MATRIX = "level"
# Functions of let/binding expressions: name -> allowed argument counts (None: two or more).
FUNCTIONS: dict[str, int | None] = {
    "abs": 1, "sqrt": 1, "exp": 1, "log": 1, "min": None, "max": None, "clip": 3,
    # elementary functions (FuzzyLite's Function terms have them): radians, IEEE results
    "log10": 1, "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "sinh": 1, "cosh": 1, "tanh": 1,
    "floor": 1, "ceil": 1, "atan2": 2, "pow": 2, "fmod": 2,
    # comparisons, 1 or 0 (FuzzyLite's Function terms have them), NaN when either side is NaN
    "lt": 2, "le": 2, "gt": 2, "ge": 2, "eq": 2, "neq": 2,
}
COMPARISONS = ("lt", "le", "gt", "ge", "eq", "neq")  # their values have no unit
AGGREGATES = ("mean", "max", "min")

DEFAULT_SIGNAL_RANGE = (0.0, 10.0)
"""Where `riskdsl test` searches a signal that no input reads directly (one read only through
an expression), unless a property's `when` bounds it."""

DEFAULT_TOLERANCE = 1e-12
"""Allowed difference of a property's `==` and of a monotone step, unless it says `within`."""


def _display_path(path: Path) -> str:
    rel = os.path.relpath(path)
    return path.as_posix() if rel.startswith("..") else Path(rel).as_posix()


# --------------------------------------------------------------------------- loading


def _load_modules(root: Path, diags: list[Diagnostic]) -> list[ir.Module]:
    """Parse ``root`` and its imports, dependencies first; report cycles and missing files."""
    done: dict[Path, ir.Module | None] = {}
    order: list[ir.Module] = []
    stack: list[Path] = []
    budget = [0]  # bytes read so far, for MAX_MODEL_BYTES

    def visit(path: Path, used_at: Span | None) -> None:
        if path in stack:
            cycle = " -> ".join(_display_path(p) for p in stack[stack.index(path) :] + [path])
            diags.append(Diagnostic("error", f"import cycle: {cycle}", used_at))
            return
        if path in done:
            return
        try:
            # Regular files only, within the model's size budget (riskdsl.lang.source).
            data = read_bytes(path, MAX_MODEL_BYTES - budget[0])
            budget[0] += len(data)
            text = decode_utf8(data)
        except UndecodableSource as err:
            shown = _display_path(path)
            register_source(shown, err.text)
            diags.append(Diagnostic("error", str(err), Span(shown, err.line, err.col, err.line, err.col + 1)))
            done[path] = None
            return
        except SourceError as err:
            reason, hint = str(err), ""
            if reason.startswith("too large"):
                before = f", {budget[0]} of them in the files loaded before it" if budget[0] else ""
                reason = f"too large: a model's files may have {MAX_MODEL_BYTES} bytes together{before}"
            if reason == os.strerror(errno.ENOENT) and path.parent.is_dir():
                # Compare stems: a shared `.risk` suffix would make any two names look alike.
                stems = {p.stem: p.name for p in path.parent.glob("*.risk")}
                close = difflib.get_close_matches(path.stem, sorted(stems), n=1, cutoff=0.6)
                hint = f"; did you mean '{stems[close[0]]}'?" if close else ""
            diags.append(Diagnostic("error", f"cannot read '{_display_path(path)}': {reason}{hint}", used_at))
            done[path] = None
            return
        try:
            module = parse_text(text, _display_path(path))
        except RiskDslError as err:
            diags.extend(err.diagnostics)
            done[path] = None
            return
        stack.append(path)
        for decl in module.decls:
            if isinstance(decl, ir.UseDecl):
                visit(safe_resolve(path.parent / decl.path), decl.span)
        stack.pop()
        done[path] = module
        order.append(module)

    visit(safe_resolve(root), None)
    return order


# --------------------------------------------------------------------------- checking


@dataclass
class _Checker:
    modules: list[ir.Module]
    root_file: str
    diags: list[Diagnostic] = field(default_factory=list)
    decls: dict[str, ir.Decl] = field(default_factory=dict)
    steps: list[tuple[ir.Step, set[str]]] = field(default_factory=list)  # step, keys it reads
    signals_used: list[str] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)

    # -- reporting
    def error(self, span: Span | None, message: str) -> None:
        self.diags.append(Diagnostic("error", message, span))

    def warning(self, span: Span | None, message: str) -> None:
        self.diags.append(Diagnostic("warning", message, span))

    # -- global names
    def collect(self) -> None:
        for module in self.modules:
            seen_props: dict[str, ir.ExpectDecl] = {}
            for decl in module.decls:
                if isinstance(decl, ir.UseDecl):
                    continue
                if isinstance(decl, ir.ExpectDecl):
                    # Property names are the file's own: two factor files may both say `every_rule_fires`.
                    first_prop = seen_props.setdefault(decl.ident.name, decl)
                    if first_prop is not decl:
                        self.error(decl.ident.span, f"property '{decl.ident.name}' is already defined at "
                                   f"{first_prop.ident.span}")
                    continue
                name = decl.ident.name
                if name in self.decls:
                    first = self.decls[name]
                    self.error(decl.ident.span, f"'{name}' is already defined at {first.ident.span}")  # type: ignore[union-attr]
                else:
                    self.decls[name] = decl

    def of(self, kind: type, ident: ir.Ident, what: str) -> ir.Decl | None:
        """The declaration ``ident`` names, which must be a ``kind``; reports otherwise."""
        decl = self.decls.get(ident.name)
        if isinstance(decl, kind):
            return decl
        choices = [n for n, d in self.decls.items() if isinstance(d, kind)]
        if decl is None:
            self.error(ident.span, f"unknown {what} '{ident.name}'{did_you_mean(ident.name, choices)}")
        else:
            self.error(ident.span, f"'{ident.name}' is not a {what}")
        return None

    # -- expressions
    def value_names(self) -> Iterator[str]:
        for name, d in self.decls.items():
            if isinstance(d, ir.SignalDecl | ir.ParamDecl | ir.LetDecl | ir.RiskDecl):
                yield name

    def resolve(self, expr: ir.Expr, reads: set[str], local: dict[str, str] | None = None,
                aggregate: bool = False) -> ir.Expr:
        """Resolve names in ``expr``; ``local`` maps block input names to their keys (TSK
        consequents may read only those and params); ``aggregate`` allows mean/max/min."""
        if isinstance(expr, ir.Num):
            return expr
        if isinstance(expr, ir.Neg):
            return ir.Neg(self.resolve(expr.arg, reads, local, aggregate), expr.span)
        if isinstance(expr, ir.BinOp):
            return ir.BinOp(expr.op, self.resolve(expr.left, reads, local, aggregate),
                            self.resolve(expr.right, reads, local, aggregate), expr.span)
        if isinstance(expr, ir.Call):
            return self.resolve_call(expr, reads, local, aggregate)
        if isinstance(expr, ir.Name):
            return self.resolve_name(expr, reads, local)
        if isinstance(expr, ir.Attr):
            if local is not None:
                self.error(expr.span, "a rule consequent may read only the block's inputs and params")
                return ir.Num(math.nan, expr.span)
            return self.resolve_attr(expr, reads)
        raise TypeError(expr)  # pragma: no cover - parser builds only the above

    def resolve_call(self, expr: ir.Call, reads: set[str], local: dict[str, str] | None,
                     aggregate: bool) -> ir.Expr:
        if aggregate and expr.fn in AGGREGATES and len(expr.args) == 1:
            arg = self.resolve(expr.args[0], reads, local, aggregate=False)
            return ir.Call(f"time_{expr.fn}", (arg,), expr.span)
        args = tuple(self.resolve(a, reads, local, aggregate) for a in expr.args)
        if expr.fn not in FUNCTIONS:
            known = list(FUNCTIONS) + (list(AGGREGATES) if aggregate else [])
            hint = did_you_mean(expr.fn, known)
            if expr.fn in membership.KINDS:
                hint = (f"; a membership function is an output term of its own, with numbers as parameters "
                        f"('NAME = {expr.fn}(...)'), not part of an expression")
            elif expr.fn == "fn":
                hint = ("; a function term 'NAME = fn(EXPR)' is a term of a Mamdani output (defuzz = centroid, "
                        "bisector, mom, som or lom), not part of an expression")
            self.error(expr.span, f"unknown function '{expr.fn}'{hint}")
            return ir.Num(math.nan, expr.span)
        arity = FUNCTIONS[expr.fn]
        if arity is None and len(args) < 2 or arity is not None and len(args) != arity:
            want = "at least 2 arguments" if arity is None else f"{arity} argument{'s' * (arity > 1)}"
            self.error(expr.span, f"'{expr.fn}' takes {want}, got {len(args)}")
        return ir.Call(expr.fn, args, expr.span)

    def resolve_name(self, expr: ir.Name, reads: set[str], local: dict[str, str] | None) -> ir.Expr:
        name = expr.ident.name
        if local is not None:
            if name in local:
                return ir.Var(local[name], "output" if local[name] in self.outputs else "input", expr.span)
            if isinstance(self.decls.get(name), ir.ParamDecl):
                return ir.Var(name, "param", expr.span)
            choices = list(local) + [n for n, d in self.decls.items() if isinstance(d, ir.ParamDecl)]
            self.error(expr.ident.span, f"unknown input or param '{name}'{did_you_mean(name, choices)}")
            return ir.Num(math.nan, expr.span)
        decl = self.decls.get(name)
        if isinstance(decl, ir.SignalDecl):
            if name not in self.signals_used:
                self.signals_used.append(name)
            return ir.Var(name, "signal", expr.span)
        if isinstance(decl, ir.ParamDecl):
            return ir.Var(name, "param", expr.span)
        if isinstance(decl, ir.LetDecl):
            reads.add(name)
            return ir.Var(name, "let", expr.span)
        if isinstance(decl, ir.RiskDecl) or isinstance(decl, ir.MatrixDecl) and name in self.outputs:
            # A matrix is a value only where it is an output of its own (a root file's, unused).
            reads.add(name)
            return ir.Var(name, "output", expr.span)
        if decl is None:
            hint = did_you_mean(name, self.value_names())
            if not hint and not any(isinstance(d, ir.SignalDecl) for d in self.decls.values()):
                hint = "; signals must be declared with 'signal NAME UNIT' (or 'use' a file that declares them)"
            self.error(expr.ident.span, f"unknown name '{name}'{hint}")
        elif isinstance(decl, ir.FisDecl | ir.FactorDecl):
            self.error(expr.ident.span, f"'{name}' is a block: name one of its outputs, as '{name}.OUTPUT'")
        else:
            self.error(expr.ident.span, f"'{name}' is a {_kind_word(decl)}, not a value")
        return ir.Num(math.nan, expr.span)

    def resolve_attr(self, expr: ir.Attr, reads: set[str]) -> ir.Expr:
        block = self.decls.get(expr.block.name)
        fields: list[str]
        if isinstance(block, ir.FisDecl):
            fields = [o.ident.name for o in block.outputs]
        elif isinstance(block, ir.FactorDecl):
            fields = ["likelihood", "severity", "level"]
        else:
            blocks = [n for n, d in self.decls.items() if isinstance(d, ir.FisDecl | ir.FactorDecl)]
            if block is None:
                self.error(expr.block.span, f"unknown block '{expr.block.name}'{did_you_mean(expr.block.name, blocks)}")
            else:
                self.error(expr.block.span, f"'{expr.block.name}' is a {_kind_word(block)}, not a fis or factor")
            return ir.Num(math.nan, expr.span)
        if expr.field.name not in fields:
            self.error(expr.field.span, f"'{expr.block.name}' has no output '{expr.field.name}'"
                       f"{did_you_mean(expr.field.name, fields)}")
            return ir.Num(math.nan, expr.span)
        key = f"{expr.block.name}.{expr.field.name}"
        reads.add(key)
        return ir.Var(key, "output", expr.span)

    # -- terms and inputs
    def check_range(self, lo: float, hi: float, span: Span, what: str, *, universe: bool = True) -> None:
        """``lo < hi``; for a ``universe`` (terms, clamping, clipping computed over it) also a
        finite width: [-1e308, 1e308] would compute slopes of 0 and inf / inf = NaN."""
        if not lo < hi:
            self.error(span, f"{what} range [{lo:g}, {hi:g}] is empty: the lower bound must be below the upper")
        elif universe and (problem := membership.gap_problem(hi - lo)):
            self.error(span, f"{what} range [{lo:g}, {hi:g}]: its width {hi - lo:g} {problem}")

    def check_terms(self, terms: tuple[ir.TermDecl, ...], owner: str, lo: float, hi: float, span: Span,
                    coverage: bool = True) -> None:
        seen: dict[str, ir.TermDecl] = {}
        for t in terms:
            if t.ident.name in seen:
                self.error(t.ident.span, f"term '{t.ident.name}' of '{owner}' is already defined at {seen[t.ident.name].ident.span}")
            seen[t.ident.name] = t
            kind = membership.KINDS.get(t.mf.kind)
            if kind is None and t.mf.expr is None:
                hint = ("; a function term 'fn(EXPR)' is a term of a Mamdani output: the terms of inputs and scales are "
                        "membership functions with numbers as parameters") if t.mf.kind == "fn" else \
                    did_you_mean(t.mf.kind, membership.KINDS)
                self.error(t.mf.span, f"unknown membership function '{t.mf.kind}'{hint}")
                continue
            if not 0.0 <= t.mf.height <= 1.0:
                self.error(t.height_span or t.mf.span, f"height of term '{t.ident.name}' must be in [0, 1], "
                           f"got {t.mf.height:g}")
            if kind is None:  # a function term: checked where it is resolved
                continue
            arity = membership.arity_problem(kind, t.mf.kind, len(t.mf.params))
            if arity:
                self.error(t.mf.span, arity)
                continue
            problem = kind.check(t.mf.params)
            if problem:
                self.error(t.mf.span, f"bad parameters for '{t.mf.kind}' of term '{t.ident.name}': {problem}")
        if not terms:
            self.error(span, f"'{owner}' has no terms")
        elif (coverage and lo < hi and membership.gap_problem(hi - lo) is None
              and all(self.mf_ok(t) for t in terms)):
            self.check_coverage(terms, owner, lo, hi, span)

    def mf_ok(self, t: ir.TermDecl) -> bool:
        kind = membership.KINDS.get(t.mf.kind)
        return (kind is not None and membership.arity_problem(kind, t.mf.kind, len(t.mf.params)) is None
                and kind.check(t.mf.params) is None and 0.0 <= t.mf.height <= 1.0)

    def check_coverage(self, terms: tuple[ir.TermDecl, ...], owner: str, lo: float, hi: float, span: Span) -> None:
        """Warn about parts of the range where every term has membership 0."""
        # Overflow (exp in far sigmoid tails, ranges near the float limit) only ever gives 0 or inf
        # here, which the test below reads correctly: keep numpy's warnings off the terminal.
        with np.errstate(all="ignore"):
            self._check_coverage(terms, owner, lo, hi, span)

    def _check_coverage(self, terms: tuple[ir.TermDecl, ...], owner: str, lo: float, hi: float, span: Span) -> None:
        terms = tuple(t for t in terms if t.mf.height > 0.0)  # height 0: membership 0 everywhere
        if not terms:
            self.warning(span, f"no term of '{owner}' covers [{lo:.6g}, {hi:.6g}]: every membership is 0 there")
            return
        probes = set(np.linspace(lo, hi, 1001).tolist())
        for t in terms:
            probes.update(p for p in membership.breakpoints(t.mf.kind, t.mf.params) if lo <= p <= hi)
        xs = np.array(sorted(probes))
        # Probe between neighbours too: a gap may open strictly between two breakpoints.
        xs = np.sort(np.concatenate([xs, (xs[1:] + xs[:-1]) / 2]))
        total = sum(membership.evaluate(t.mf.kind, t.mf.params, xs) for t in terms)
        holes = total <= 0.0
        if holes.any():
            idx = np.flatnonzero(holes)
            start = xs[idx[0]]
            end = xs[idx[0]]
            for i in idx[1:]:
                if i != idx[0] + 1 and xs[i] - end > (hi - lo) * 2e-3:
                    break
                end = xs[i]
            self.warning(span, f"no term of '{owner}' covers [{start:.6g}, {end:.6g}]: every membership is 0 there")

    def check_input(self, decl: ir.InputDecl, block: str, reads: set[str]) -> ir.FisInput:
        self.check_range(decl.lo, decl.hi, decl.range_span or decl.span, f"input '{decl.ident.name}'")
        binding = self.resolve(decl.binding, reads)
        self.check_terms(decl.terms, decl.ident.name, decl.lo, decl.hi, decl.ident.span)
        key = f"{block}.{decl.ident.name}"
        self.units[key] = decl.unit
        return ir.FisInput(key, decl.lo, decl.hi, binding, decl.terms, decl.span)

    def check_inputs(self, decls: tuple[ir.InputDecl, ...], block: str, reads: set[str]) -> tuple[ir.FisInput, ...]:
        seen: dict[str, ir.InputDecl] = {}
        out = []
        for d in decls:
            if d.ident.name in seen:
                self.error(d.ident.span, f"input '{d.ident.name}' of '{block}' is already defined at {seen[d.ident.name].ident.span}")
                continue
            seen[d.ident.name] = d
            out.append(self.check_input(d, block, reads))
        return tuple(out)

    def settings(self, settings: tuple[ir.Setting, ...], block: str, quiet: bool = False) -> dict[str, object]:
        """The block's settings with their defaults: ``and``, ``or``, ``defuzz``,
        ``implication``, ``aggregation`` (names), ``resolution`` (int), ``activation``
        (:class:`ir.Activation`), and ``given``: the settings written, by key. ``block`` is
        ``fis``, ``factor`` or ``matrix``; ``quiet`` computes without reporting (a matrix's
        settings are read again for every factor that uses it)."""
        report = self.error if not quiet else (lambda span, message: None)
        values: dict[str, object] = {"and": "prod", "or": "probor", "defuzz": "wtaver", "implication": "min",
                                     "aggregation": "max", "resolution": 1000, "activation": ir.Activation()}
        given: dict[str, ir.Setting] = {}
        names = {"and": AND_OPS, "or": OR_OPS, "defuzz": DEFUZZ if block == "fis" else TSK_DEFUZZ,
                 "implication": AND_OPS, "aggregation": OR_OPS}
        for st in settings:
            if st.key in given:
                report(st.span, f"'{st.key}' is set twice")
            given[st.key] = st
            if st.key in MAMDANI_KEYS and block != "fis":
                report(st.span, f"'{st.key}' applies to Mamdani blocks only, and a {block} is a Takagi-Sugeno "
                       "block (Mamdani blocks are fis blocks with defuzz = centroid, bisector, mom, som or lom)")
                continue
            if st.key == "resolution":
                n = st.number
                if n is None or st.args is not None or n != int(n) or not 2 <= n <= MAX_RESOLUTION:
                    report(st.value.span if st.args is None else st.span,
                           f"'resolution' must be a whole number from 2 to {MAX_RESOLUTION} (the points at which "
                           f"an output's range is sampled), got '{st.value.name}{'(...)' if st.args is not None else ''}'")
                else:
                    values["resolution"] = int(n)
                continue
            if st.key == "activation":
                act = self.activation(st, report)
                if act is not None:
                    values["activation"] = act
                continue
            allowed = names[st.key]
            if st.number is not None or st.value.name not in allowed:
                if block != "fis" and st.key == "defuzz" and st.value.name in ir.MAMDANI:
                    report(st.value.span, f"'defuzz' of a {block} must be one of {', '.join(allowed)}, got "
                           f"'{st.value.name}': a {block} is a Takagi-Sugeno block (Mamdani defuzzifiers need a "
                           "fis whose outputs have membership terms)")
                else:
                    hint = did_you_mean(st.value.name, allowed)
                    if not hint and allowed is AND_OPS and st.value.name in OR_OPS:
                        hint = f"; '{st.value.name}' is an s-norm, for 'or' and 'aggregation'"
                    elif not hint and allowed is OR_OPS and st.value.name in AND_OPS:
                        hint = f"; '{st.value.name}' is a t-norm, for 'and' and 'implication'"
                    report(st.value.span, f"'{st.key}' must be one of {', '.join(allowed)}, got '{st.value.name}'{hint}")
                continue
            if st.args is not None:
                report(st.span, f"'{st.key} = {st.value.name}' takes no arguments")
                continue
            values[st.key] = st.value.name
        values["given"] = given
        return values

    def activation(self, st: ir.Setting, report: Callable[[Span | None, str], None]) -> ir.Activation | None:
        """The activation method of ``activation = KIND[(ARGS)]``; None (reported) if wrong."""
        kind = st.value.name
        if st.number is not None or kind not in ACTIVATIONS:
            report(st.value.span, f"'activation' must be one of {', '.join(ACTIVATIONS)}, got '{kind}'"
                   f"{did_you_mean(kind, ACTIVATIONS)}")
            return None
        args = st.args or ()
        forms = {"general": "general", "proportional": "proportional", "first": "first(N) or first(N, T)",
                 "last": "last(N) or last(N, T)", "highest": "highest(N)", "lowest": "lowest(N)",
                 "threshold": 'threshold(OP, T), OP one of "<" "<=" "==" "!=" ">=" ">"'}
        most = {"general": 0, "proportional": 0, "first": 2, "last": 2, "highest": 1, "lowest": 1, "threshold": 2}
        if len(args) > most[kind] or kind == "threshold" and len(args) == 1:
            report(st.span, f"'activation = {kind}' takes {'no arguments' if not most[kind] else 'the form ' + forms[kind]}, "
                   f"got {len(args)} argument{'s' * (len(args) != 1)}")
            return None
        ok = True
        count, threshold, op = 1, 0.0, ">"
        if kind in ("first", "last", "highest", "lowest") and args:
            n, span = args[0]
            if isinstance(n, str) or n != int(n) or n < 1:
                report(span, f"the number of rules of '{kind}' must be a whole number >= 1, got {_arg_text(n)}")
                ok = False
            else:
                count = int(n)
        if kind in ("first", "last") and len(args) == 2 or kind == "threshold" and args:
            t, span = args[-1]
            if isinstance(t, str) or not 0.0 <= t <= 1.0:
                report(span, f"the threshold of '{kind}' must be a number in [0, 1], got {_arg_text(t)}")
                ok = False
            else:
                threshold = float(t)
        if kind == "threshold" and args:
            o, span = args[0]
            if not isinstance(o, str) or o not in THRESHOLD_OPS:
                report(span, f"the comparison of 'threshold' must be a string, one of "
                       f"{' '.join(chr(34) + x + chr(34) for x in THRESHOLD_OPS)}, got {_arg_text(o)}")
                ok = False
            else:
                op = o
        return ir.Activation(kind, count, threshold, op) if ok else None  # type: ignore[arg-type]

    # -- rules
    def antecedent(self, a: ir.Antecedent, inputs: tuple[ir.InputDecl, ...],
                   outputs: Sequence[tuple[str, list[str] | None]] = (), general: bool = True) -> ir.Antecedent:
        """``a`` resolved; ``outputs``: the block's (output, its membership terms or None for a
        Takagi-Sugeno output), which a fis rule's condition may read (FuzzyLite's chaining)
        under ``general`` activation."""
        if isinstance(a, ir.IsTerm):
            names = [i.ident.name for i in inputs]
            out_names = [o for o, _ in outputs]
            what = "input"
            if a.input.name in names:
                i = names.index(a.input.name)
                terms = [t.ident.name for t in inputs[i].terms]
            elif a.input.name in out_names:
                i = out_names.index(a.input.name)
                known = outputs[i][1]
                if known is None:
                    self.error(a.input.span, f"'{a.input.name}' is a Takagi-Sugeno output: a condition may read the "
                               "degrees of a Mamdani or Tsukamoto output's terms (its values have none)")
                    return ir.Always(a.span)
                if not general:
                    self.error(a.input.span, f"a condition on output '{a.input.name}' reads the degrees the rules "
                               "before it gave its terms, which needs 'activation = general' (FuzzyLite's other "
                               "methods compute every degree of a block before any rule concludes)")
                    return ir.Always(a.span)
                terms, what = known, "output"
            else:
                readable = [o for o, terms in outputs if terms is not None]  # outputs a condition may read
                hint = did_you_mean(a.input.name, names + readable)
                sort = "input or output" if hint and hint[len("; did you mean '"):-2] in readable else "input"
                hint = hint or (f"; the block's inputs are {', '.join(names)}" if names else "; the block has no inputs")
                self.error(a.input.span, f"unknown {sort} '{a.input.name}'{hint}")
                return ir.Always(a.span)
            ok = True
            for h in a.hedges:
                if h.name == "any":
                    self.error(h.span, f"'any' must be the last word of '{a.input.name} is ... any': it stands for "
                               "every value and takes no term")
                    ok = False
                elif h.name not in HEDGES:
                    hint = did_you_mean(h.name, HEDGES + ("any",)) or (
                        f"; hedges are {', '.join(HEDGES)} (the last name is the term)")
                    self.error(h.span, f"unknown hedge '{h.name}'{hint}")
                    ok = False
            if not ok:
                return ir.Always(a.span)
            if a.term.name == "any" and "any" not in terms:  # a term named `any` wins
                nots = int(a.negated) + sum(h.name == "not" for h in a.hedges)
                # Every hedge keeps 1 and 0 as they are, except `not`: the parity of the `not`s decides.
                return ir.NotA(ir.Always(a.span), a.span) if nots % 2 else ir.Always(a.span)
            if a.term.name not in terms:
                hint = did_you_mean(a.term.name, terms)
                if not hint and a.term.name in HEDGES:
                    hint = f": '{a.term.name}' is a hedge, and a hedge needs a term after it"
                self.error(a.term.span, f"unknown term '{a.term.name}' of {what} '{a.input.name}'{hint}")
                return ir.Always(a.span)
            hedges = tuple(h.name for h in a.hedges)
            if what == "output":
                return ir.IsOut(i, terms.index(a.term.name), a.negated, a.span, hedges)
            return ir.IsIdx(i, terms.index(a.term.name), a.negated, a.span, hedges)
        if isinstance(a, ir.NotA):
            return ir.NotA(self.antecedent(a.arg, inputs, outputs, general), a.span)
        if isinstance(a, ir.AndA | ir.OrA):
            return type(a)(self.antecedent(a.left, inputs, outputs, general),
                           self.antecedent(a.right, inputs, outputs, general), a.span)
        return a

    def check_weight(self, rule: ir.Rule) -> None:
        if not 0.0 <= rule.weight <= 1.0:
            self.error(rule.weight_span or rule.span, f"rule weight must be in [0, 1], got {rule.weight:g}")

    # -- declarations
    def check_scale(self, d: ir.ScaleDecl) -> None:
        self.check_range(d.lo, d.hi, d.range_span or d.span, f"scale '{d.ident.name}'")
        self.check_terms(d.terms, d.ident.name, d.lo, d.hi, d.ident.span)

    def check_param(self, d: ir.ParamDecl) -> None:
        self.check_range(d.lo, d.hi, d.range_span or d.span, f"param '{d.ident.name}'", universe=False)
        if d.unit:
            self.units[d.ident.name] = d.unit
        if d.lo < d.hi and not d.lo <= d.default <= d.hi:
            self.error(d.default_span or d.span,
                       f"default {d.default:g} of param '{d.ident.name}' is outside its range [{d.lo:g}, {d.hi:g}]")

    def check_let(self, d: ir.LetDecl) -> None:
        reads: set[str] = set()
        expr = self.resolve(d.expr, reads)
        self.steps.append((ir.LetStep(d.ident.name, expr, d.span), reads))

    def check_fis(self, d: ir.FisDecl) -> None:
        name = d.ident.name
        reads: set[str] = set()
        ops = self.settings(d.settings, "fis")
        defuzz = str(ops["defuzz"])
        mamdani = defuzz in ir.MAMDANI
        given: dict[str, ir.Setting] = ops["given"]  # type: ignore[assignment]
        if not mamdani:
            for key in MAMDANI_KEYS:
                if key in given:
                    self.error(given[key].span, f"'{key}' applies to Mamdani blocks only (defuzz = centroid, "
                               f"bisector, mom, som or lom), and fis '{name}' has defuzz = {defuzz}")
        inputs = self.check_inputs(d.inputs, name, reads)
        local = {i.ident.name: f"{name}.{i.ident.name}" for i in d.inputs}
        outputs: list[ir.FisOutput] = []
        out_terms: list[dict[str, ir.Expr]] = []  # Takagi-Sugeno outputs: term -> value
        out_mfs: list[list[str] | None] = []  # membership outputs: their term names
        skipped_terms: list[set[str]] = []
        first_kind: tuple[bool, ir.OutputDecl] | None = None  # (membership?, output) of the first output
        earlier: dict[str, str] = {}  # the outputs declared so far: name -> key
        pending = {o.ident.name for o in d.outputs} - set(local)
        for o in d.outputs:
            self.check_range(o.lo, o.hi, o.range_span or o.span, f"output '{o.ident.name}'")
            if (o.default is not None and not math.isnan(o.default) and o.lo < o.hi
                    and not o.lo <= o.default <= o.hi):
                self.error(o.default_span or o.span, f"default {o.default:g} of output '{o.ident.name}' is outside "
                           f"its range [{o.lo:g}, {o.hi:g}]")
            if o.ident.name in [x.key.split(".", 1)[1] for x in outputs] or o.ident.name in local:
                self.error(o.ident.span, f"'{o.ident.name}' is already a name in fis '{name}'")
                continue
            skipped: set[str] = set()  # terms reported as of the wrong sort: no cascade of unknown terms
            sorted_terms = o.terms  # the terms whose sort (value or membership) says the output's
            if not mamdani:
                for t in o.terms:
                    if isinstance(t.value, ir.Call) and t.value.fn == "fn":
                        self.fn_outside_mamdani(t.value.span, name, defuzz)
                        skipped.add(t.ident.name)
                sorted_terms = tuple(t for t in o.terms if t.ident.name not in skipped)
            is_mf = [_is_membership(t.value) for t in sorted_terms]
            fuzzy = mamdani or bool(is_mf) and is_mf[0]
            if not mamdani:
                odd = next((t for t, m in zip(sorted_terms, is_mf) if m != fuzzy), None)
                if odd is not None:
                    sorts = ("a membership function", "a value") if fuzzy else ("a value", "a membership function")
                    self.error(odd.value.span, f"output '{o.ident.name}' mixes values and membership terms: "
                               f"'{sorted_terms[0].ident.name}' is {sorts[0]} and '{odd.ident.name}' {sorts[1]}; an "
                               "output's terms are all values (Takagi-Sugeno) or all membership functions (Tsukamoto)")
                    skipped |= {t.ident.name for t, m in zip(sorted_terms, is_mf) if m != fuzzy}
                if first_kind is None:
                    first_kind = (fuzzy, o)
                elif first_kind[0] != fuzzy:
                    mf_out, value_out = (o, first_kind[1]) if fuzzy else (first_kind[1], o)
                    self.error(o.ident.span, f"fis '{name}' mixes Takagi-Sugeno outputs (with values, as "
                               f"'{value_out.ident.name}') and Tsukamoto outputs (with membership terms, as "
                               f"'{mf_out.ident.name}'): a block's outputs are all one or all the other")
            key = f"{name}.{o.ident.name}"
            default = o.lo if o.default is None else o.default
            if fuzzy:
                mfs = self.output_memberships(o, name, defuzz, mamdani, int(ops["resolution"]))  # type: ignore[call-overload]
                skipped |= {t.ident.name for t in o.terms if t.ident.name not in {m.ident.name for m in mfs}}
                outputs.append(ir.FisOutput(key, o.lo, o.hi, default, o.span, mfs, o.clip))
                out_terms.append({})
                out_mfs.append([t.ident.name for t in mfs])
            else:
                terms: dict[str, ir.Expr] = {}
                for t in o.terms:
                    if t.ident.name in skipped:
                        continue
                    if t.ident.name in terms:
                        self.error(t.ident.span, f"term '{t.ident.name}' of output '{o.ident.name}' is already defined")
                    if t.height is not None:
                        self.error(t.height_span or t.span, f"'height' applies to membership terms, and '{t.ident.name}' "
                                   f"of output '{o.ident.name}' is a value")
                    if isinstance(t.value, ir.Call) and t.value.fn in membership.KINDS:  # with an expression
                        self.error(t.value.span, f"the membership function '{t.value.fn}' takes numbers only, as "
                                   f"'{t.value.fn}({', '.join(membership.KINDS[t.value.fn].params)})'")
                        terms[t.ident.name] = ir.Num(math.nan, t.value.span)
                        continue
                    # A value may read the outputs declared before its own (FuzzyLite defuzzifies
                    # them in that order and reads their values of this evaluation); not later ones.
                    later = next((n for n in _names(t.value) if isinstance(n, ir.Name) and n.ident.name in pending),
                                 None)
                    if later is not None:
                        read = "itself" if later.ident.name == o.ident.name else \
                            f"output '{later.ident.name}', declared after it"
                        self.error(later.span, f"output '{o.ident.name}' reads {read}: a value may read the block's "
                                   "inputs, params and the outputs declared before its own")
                        terms[t.ident.name] = ir.Num(math.nan, t.value.span)
                        continue
                    value = self.resolve(t.value, reads, {**local, **earlier})
                    if isinstance(value, ir.Num) and not o.lo <= value.value <= o.hi:
                        self.error(t.value.span, f"value {value.value:g} of term '{t.ident.name}' is outside the range "
                                   f"[{o.lo:g}, {o.hi:g}] of output '{o.ident.name}'")
                    terms[t.ident.name] = value
                outputs.append(ir.FisOutput(key, o.lo, o.hi, default, o.span, (), o.clip))
                out_terms.append(terms)
                out_mfs.append(None)
            self.units[key] = o.unit
            self.outputs.append(key)
            skipped_terms.append(skipped)
            earlier[o.ident.name] = key
            pending.discard(o.ident.name)
        if not d.outputs:
            self.error(d.ident.span, f"fis '{name}' has no outputs")
        out_names = [o.key.split(".", 1)[1] for o in outputs]
        rules: list[ir.FisRule] = []
        for r in d.rules:
            self.check_weight(r)
            ante = self.antecedent(r.antecedent, d.inputs, list(zip(out_names, out_mfs)),
                                   getattr(ops["activation"], "kind", "general") == "general")
            cons: list[tuple[int, ir.Expr]] = []
            fuzzy_cons: list[tuple[int, int, tuple[str, ...]]] = []
            cons_hedges: list[tuple[str, ...]] = []
            for c in r.consequents:
                if c.output is None:
                    self.error(c.span, "a fis rule consequent names an output and a term, as 'OUTPUT is TERM'")
                    continue
                if c.output.name not in out_names:
                    self.error(c.output.span, f"unknown output '{c.output.name}'{did_you_mean(c.output.name, out_names)}")
                    continue
                k = out_names.index(c.output.name)
                assert c.term is not None
                mf_names = out_mfs[k]
                known = mf_names if mf_names is not None else list(out_terms[k])
                if c.term.name in skipped_terms[k]:
                    continue
                if c.term.name not in known:
                    hint = did_you_mean(c.term.name, known)
                    if not hint and c.term.name in HEDGES:
                        hint = f": '{c.term.name}' is a hedge, and a hedge needs a term after it"
                    self.error(c.term.span, f"unknown term '{c.term.name}' of output '{c.output.name}'{hint}")
                    continue
                if any(k == j for j, _ in cons) or any(k == j for j, _, _ in fuzzy_cons):
                    self.error(c.span, f"output '{c.output.name}' appears twice in one rule")
                if any(h.name == "any" for h in c.hedges):
                    h = next(h for h in c.hedges if h.name == "any")
                    self.error(h.span, "'any' is for antecedents ('x is any'): a consequent concludes a term")
                    continue
                if mf_names is not None:
                    fuzzy_cons.append((k, mf_names.index(c.term.name), tuple(h.name for h in c.hedges)))
                    continue
                cons.append((k, out_terms[k][c.term.name]))
                cons_hedges.append(tuple(h.name for h in c.hedges))  # they weight this value's degree
            rules.append(ir.FisRule(ante, tuple(cons), r.weight, r.span, tuple(fuzzy_cons),
                                    tuple(cons_hedges) if any(cons_hedges) else ()))
        self.check_rules_present(d.rules, d.ident.span, name)
        self.steps.append((self.fis_step(name, inputs, tuple(outputs), tuple(rules), ops, d.span), reads))

    def output_memberships(self, o: ir.OutputDecl, block: str, defuzz: str, mamdani: bool,
                           resolution: int) -> tuple[ir.TermDecl, ...]:
        """The membership terms of a Mamdani or Tsukamoto output (reported: values among them,
        and, for Tsukamoto, kinds without an inverse)."""
        out: list[ir.TermDecl] = []
        for t in o.terms:
            if mamdani and isinstance(t.value, ir.Call) and t.value.fn == "fn":
                fn = self.function_term(t.value, o, resolution)
                if fn is not None:
                    height = 1.0 if t.height is None else t.height
                    out.append(ir.TermDecl(t.ident, ir.Membership("fn", (), t.value.span, height, fn), t.span,
                                           t.height_span))
                continue
            if not _is_membership(t.value):
                if mamdani:  # in a Tsukamoto block, a mix is reported with the output
                    self.error(t.value.span, f"term '{t.ident.name}' of output '{o.ident.name}' must be a membership "
                               f"function with numbers as parameters (as 'tri(0, 5, 10)'): fis '{block}' is a Mamdani "
                               f"block (defuzz = {defuzz})")
                continue
            call = t.value
            assert isinstance(call, ir.Call)
            params = tuple(a.value for a in call.args if isinstance(a, ir.Num))
            height = 1.0 if t.height is None else t.height
            mf = ir.Membership(call.fn, params, call.span, height)
            if not mamdani and call.fn not in membership.MONOTONE:
                self.error(call.span, f"'{call.fn}' cannot be a term of a Tsukamoto output (defuzz = {defuzz} with "
                           f"membership terms), which needs a monotone function with an inverse: one of "
                           f"{', '.join(membership.MONOTONE)}; or make the block Mamdani (defuzz = centroid, ...)")
            out.append(ir.TermDecl(t.ident, mf, t.span, t.height_span))
        self.check_terms(tuple(out), o.ident.name, o.lo, o.hi, o.ident.span, coverage=False)
        return tuple(out)

    def fn_outside_mamdani(self, span: Span, block: str, defuzz: str) -> None:
        self.error(span, f"a function term 'fn(EXPR)' is a term of a Mamdani output (defuzz = centroid, bisector, "
                   f"mom, som or lom), and fis '{block}' has defuzz = {defuzz}")

    def function_term(self, call: ir.Call, o: ir.OutputDecl, resolution: int) -> ir.Expr | None:
        """A Mamdani output's ``fn(EXPR)`` term (FuzzyLite's Function): EXPR resolved, reading
        the output's own value (as ``Var("$y")``) and numbers, and a number at every point the
        output is sampled at; None when it is an error."""
        if len(call.args) != 1:
            self.error(call.span, f"'fn' takes one expression, the membership as a function of "
                       f"'{o.ident.name}', got {len(call.args)} arguments")
            return None
        other = next((n for n in _names(call.args[0]) if isinstance(n, ir.Attr) or n.ident.name != o.ident.name),
                     None)
        if other is not None:
            text = f"{other.block.name}.{other.field.name}" if isinstance(other, ir.Attr) else other.ident.name
            self.error(other.span, f"a function term of output '{o.ident.name}' reads '{o.ident.name}' and numbers "
                       f"only (it is tabulated on the output's range when the model is compiled), not '{text}'")
            return None
        errors = sum(d.severity == "error" for d in self.diags)
        expr = self.resolve(call.args[0], set(), {o.ident.name: "$y"})
        if sum(d.severity == "error" for d in self.diags) != errors or not o.lo < o.hi:
            return None
        # No term is NaN at a number: CasADi's min and max drop NaN. (Values outside [0, 1] are
        # kept, as FuzzyLite keeps them: its own terms/function example dips below 0.)
        from riskdsl.compile.lower import Ref, eval_node, expr_node, grid  # compile reads lang, not the reverse

        ys = grid(o.lo, o.hi, resolution)
        with np.errstate(all="ignore"):
            values = np.broadcast_to(np.asarray(eval_node(expr_node(expr, lambda key: Ref("$y")), {"$y": ys}), dtype=float),
                                     ys.shape)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            self.error(call.span, f"function term of output '{o.ident.name}' must be a number where the output is "
                       f"sampled, but it is {values[i]:g} at {o.ident.name} = {ys[i]:g}")
            return None
        return expr

    def check_rules_present(self, rules: Iterable[ir.Rule], span: Span, what: str) -> None:
        if not list(rules):
            self.error(span, f"'{what}' has no rules")

    def fis_step(self, name: str, inputs: tuple[ir.FisInput, ...], outputs: tuple[ir.FisOutput, ...],
                 rules: tuple[ir.FisRule, ...], ops: dict[str, object], span: Span) -> ir.FisStep:
        return ir.FisStep(name, inputs, outputs, rules, str(ops["and"]), str(ops["or"]), str(ops["defuzz"]), span,
                          str(ops["implication"]), str(ops["aggregation"]), int(ops["resolution"]),  # type: ignore[call-overload]
                          ops["activation"])  # type: ignore[arg-type]

    def check_matrix(self, d: ir.MatrixDecl) -> bool:
        """Validate a matrix declaration; True when it can be lowered."""
        ok = True
        self.check_range(d.lo, d.hi, d.range_span or d.span, f"matrix '{d.ident.name}'")
        self.settings(d.settings, "matrix")
        scales = [self.of(ir.ScaleDecl, s, "scale") for s in (d.row_scale, d.col_scale)]
        if None in scales:
            return False
        rows_s, cols_s = scales
        assert isinstance(rows_s, ir.ScaleDecl) and isinstance(cols_s, ir.ScaleDecl)
        ok &= self._match_terms(d.columns, cols_s, d, "column")
        ok &= self._match_terms(tuple(r.ident for r in d.rows), rows_s, d, "row")
        for row in d.rows:
            if len(row.values) != len(d.columns):
                self.error(row.ident.span, f"row '{row.ident.name}' of matrix '{d.ident.name}' has {len(row.values)} "
                           f"values, expected {len(d.columns)} (one per column)")
                ok = False
            for value, span in row.values:
                if not d.lo <= value <= d.hi:
                    self.error(span, f"value {value:g} is outside the range [{d.lo:g}, {d.hi:g}] of matrix '{d.ident.name}'")
                    ok = False
        return ok

    def _match_terms(self, given: tuple[ir.Ident, ...], scale: ir.ScaleDecl, d: ir.MatrixDecl, what: str) -> bool:
        names = [t.ident.name for t in scale.terms]
        ok = True
        seen: set[str] = set()
        for g in given:
            if g.name not in names:
                self.error(g.span, f"unknown {what} '{g.name}': not a term of scale '{scale.ident.name}'"
                           f"{did_you_mean(g.name, names)}")
                ok = False
            elif g.name in seen:
                self.error(g.span, f"{what} '{g.name}' appears twice in matrix '{d.ident.name}'")
                ok = False
            seen.add(g.name)
        missing = [n for n in names if n not in seen]
        if missing:
            self.error(d.ident.span, f"matrix '{d.ident.name}' is incomplete: no {what} for "
                       f"{', '.join(repr(m) for m in missing)} of scale '{scale.ident.name}'")
            ok = False
        return ok

    def matrix_step(self, d: ir.MatrixDecl, name: str, bind_row: ir.Expr, bind_col: ir.Expr,
                    out_key: str) -> ir.FisStep:
        """Lower a (checked) matrix to a zero-order TSK block with one rule per cell."""
        rows_s = self.decls[d.row_scale.name]
        cols_s = self.decls[d.col_scale.name]
        assert isinstance(rows_s, ir.ScaleDecl) and isinstance(cols_s, ir.ScaleDecl)
        inputs = (
            ir.FisInput(f"{name}:{rows_s.ident.name}", rows_s.lo, rows_s.hi, bind_row, rows_s.terms, d.span),
            ir.FisInput(f"{name}:{cols_s.ident.name}", cols_s.lo, cols_s.hi, bind_col, cols_s.terms, d.span),
        )
        row_names = [t.ident.name for t in rows_s.terms]
        col_names = [t.ident.name for t in cols_s.terms]
        rules = []
        for row in d.rows:
            for col, (value, span) in zip(d.columns, row.values):
                ante = ir.AndA(ir.IsIdx(0, row_names.index(row.ident.name), False, span),
                               ir.IsIdx(1, col_names.index(col.name), False, span), span)
                rules.append(ir.FisRule(ante, ((0, ir.Num(value, span)),), 1.0, span))
        ops = self.settings(d.settings, "matrix", quiet=True)  # reported by check_matrix
        output = ir.FisOutput(out_key, d.lo, d.hi, d.lo, d.span)
        return self.fis_step(name, inputs, (output,), tuple(rules), ops, d.span)

    def check_factor(self, d: ir.FactorDecl) -> None:
        name = d.ident.name
        reads: set[str] = set()
        ops = self.settings(d.settings, "factor")
        inputs = self.check_inputs(d.inputs, name, reads)
        local = {i.ident.name: f"{name}.{i.ident.name}" for i in d.inputs}
        if len(d.via) > 1:
            self.error(d.via[1].span, f"factor '{name}' names its matrix twice")
        via = d.via[0] if d.via else ir.Ident(DEFAULT_MATRIX, d.ident.span)
        mat = self.of(ir.MatrixDecl, via, "matrix")
        if not d.via and mat is None:
            self.diags[-1] = Diagnostic("error", f"factor '{name}' needs a risk matrix: declare or 'use' a matrix "
                                        f"named '{DEFAULT_MATRIX}', or name one with 'via MATRIX'", d.ident.span)
        for blocks, what in ((d.likelihood, "likelihood"), (d.severity, "severity")):
            if len(blocks) != 1:
                self.error(d.ident.span, f"factor '{name}' needs exactly one '{what}' block, found {len(blocks)}")
        if not isinstance(mat, ir.MatrixDecl) or not d.likelihood or not d.severity:
            return
        rows_s, cols_s = self.decls.get(mat.row_scale.name), self.decls.get(mat.col_scale.name)
        if not isinstance(rows_s, ir.ScaleDecl) or not isinstance(cols_s, ir.ScaleDecl):
            return  # reported with the matrix
        l_key, s_key, lvl_key = f"{name}.likelihood", f"{name}.severity", f"{name}.level"
        rules: list[ir.FisRule] = []
        for r in d.likelihood[0]:
            rules.append(self.factor_rule(r, d.inputs, local, rows_s, None, 0, reads))
        cols = [t.ident.name for t in cols_s.terms]
        levels: list[str] = []
        for lv in d.severity_levels:
            if lv.name not in cols:
                self.error(lv.span, f"unknown severity level '{lv.name}': not a term of scale '{cols_s.ident.name}'"
                           f"{did_you_mean(lv.name, cols)}")
            elif lv.name in levels:
                self.error(lv.span, f"severity level '{lv.name}' is listed twice")
            else:
                levels.append(lv.name)
        for r in d.severity[0]:
            rules.append(self.factor_rule(r, d.inputs, local, cols_s, levels, 1, reads))
        self.check_rules_present(d.likelihood[0], d.ident.span, f"{name}.likelihood")
        self.check_rules_present(d.severity[0], d.ident.span, f"{name}.severity")
        # No severity rule firing means none of the allowed levels applies more than the least.
        least = min((t for t in cols_s.terms if t.ident.name in levels), key=lambda t: cols.index(t.ident.name), default=None)
        s_default = cols_s.lo if least is None else membership.representative(least.mf.kind, least.mf.params, cols_s.lo, cols_s.hi)
        outputs = (ir.FisOutput(l_key, rows_s.lo, rows_s.hi, rows_s.lo, d.span),
                   ir.FisOutput(s_key, cols_s.lo, cols_s.hi, s_default, d.span))
        self.steps.append((self.fis_step(name, inputs, outputs, tuple(rules), ops, d.span), reads))
        span = d.via[0].span if d.via else d.span
        step = self.matrix_step(mat, lvl_key, ir.Var(l_key, "output", span), ir.Var(s_key, "output", span), lvl_key)
        self.steps.append((step, {l_key, s_key}))
        self.outputs += [l_key, s_key, lvl_key]

    def factor_rule(self, r: ir.Rule, inputs: tuple[ir.InputDecl, ...], local: dict[str, str],
                    scale: ir.ScaleDecl, allowed: list[str] | None, out: int, reads: set[str]) -> ir.FisRule:
        self.check_weight(r)
        ante = self.antecedent(r.antecedent, inputs)
        what = "likelihood" if out == 0 else "severity"
        cons: list[tuple[int, ir.Expr]] = []
        if len(r.consequents) != 1 or r.consequents[0].output is not None:
            self.error(r.consequents[0].span, f"a {what} rule concludes one {what} term (or, for likelihood, a number)")
            return ir.FisRule(ante, (), r.weight, r.span)
        c = r.consequents[0]
        terms = {t.ident.name: t for t in scale.terms}
        if c.term is not None:
            choices = allowed if allowed is not None else list(terms)
            if c.term.name not in choices:
                extra = f" (allowed severity levels: {', '.join(choices)})" if allowed is not None and c.term.name in terms else ""
                self.error(c.term.span, f"'{c.term.name}' is not a {what} level of this factor{extra}"
                           f"{did_you_mean(c.term.name, choices) if not extra else ''}")
            else:
                t = terms[c.term.name]
                value = membership.representative(t.mf.kind, t.mf.params, scale.lo, scale.hi)
                cons.append((out, ir.Num(value, c.span)))
        elif allowed is not None:
            self.error(c.span, f"a severity rule concludes one of the factor's severity levels ({', '.join(allowed)})")
        else:
            assert c.value is not None
            value_expr = self.resolve(c.value, reads, local)
            if isinstance(value_expr, ir.Num) and not scale.lo <= value_expr.value <= scale.hi:
                self.error(c.span, f"likelihood {value_expr.value:g} is outside the range [{scale.lo:g}, {scale.hi:g}] "
                           f"of scale '{scale.ident.name}'")
            cons.append((out, value_expr))
        return ir.FisRule(ante, tuple(cons), r.weight, r.span)

    def check_risk(self, d: ir.RiskDecl) -> str | None:
        factors = [n for n, x in self.decls.items() if isinstance(x, ir.FactorDecl)]
        if d.factors is None:
            chosen = factors
        else:
            chosen = []
            for f in d.factors:
                if self.of(ir.FactorDecl, f, "factor") is not None:
                    if f.name in chosen:
                        self.error(f.span, f"factor '{f.name}' is listed twice")
                    chosen.append(f.name)
        if not chosen and d.factors is None:  # listed names that are not factors are reported above
            self.error(d.span, "logsumexp(factors) needs at least one factor, and the model declares none")
        if d.base is not None and (d.base <= 0 or d.base == 1):
            self.error(d.span, f"log base must be positive and not 1, got {d.base:g}")
        key = d.ident.name
        levels = tuple(f"{f}.level" for f in chosen)
        self.steps.append((ir.RiskStep(key, levels, d.base, d.span), set(levels)))
        self.outputs.append(key)
        return key

    def check_objective(self, d: ir.ObjectiveDecl) -> ir.ObjectiveDecl:
        reads: set[str] = set()
        expr = self.resolve(d.expr, reads, aggregate=True)
        bare = _bare_sample(expr)
        if bare is not None:
            self.error(bare.span, f"'{bare.key}' is a per-sample value: an objective must reduce it over time "
                       "with mean(), max() or min()")
        return ir.ObjectiveDecl(d.ident, expr, d.span)

    def check_require(self, d: ir.RequireDecl) -> ir.Constraint:
        reads: set[str] = set()
        left = self.resolve(d.left, reads, aggregate=True)
        right = self.resolve(d.right, reads, aggregate=True)
        aggregated = _has_aggregate(left) or _has_aggregate(right)
        bare = _bare_sample(left) or _bare_sample(right)
        if aggregated and bare is not None:
            self.error(bare.span, f"'{bare.key}' is a per-sample value beside a time aggregate: write the whole "
                       "constraint per sample (it must then hold at every sample) or reduce every per-sample "
                       "value with mean(), max() or min()")
        unit = self.unit_of(left, d.left.span)
        other = self.unit_of(right, d.right.span)
        if unit is not None and other is not None and unit != other:
            self.error(d.span, f"the two sides of '{d.ident.name}' have different units: {unit} and {other}")
        diff = ir.BinOp("-", left, right, d.span) if d.op == ">=" else ir.BinOp("-", right, left, d.span)
        per_sample = not aggregated
        margin: ir.Expr = ir.Call("time_min", (diff,), d.span) if per_sample else diff
        violation = ir.Call("max", (ir.Num(0.0, d.span), ir.Neg(margin, d.span)), d.span)
        direct = [v.key for v in ir.expr_vars(margin) if v.kind == "signal"]
        return ir.Constraint(d.ident.name, d.op, per_sample, margin, violation, tuple(dict.fromkeys(direct)),
                             unit if unit is not None else other, d.span)

    def unit_of(self, e: ir.Expr, span: Span) -> str | None:
        """The unit of ``e`` where the units of its values say it, reporting sums and
        comparisons of values in different units; None when it is not known (numbers,
        products and quotients: the language has no unit algebra)."""
        if isinstance(e, ir.Var):
            u = self.units.get(e.key)
            return u or None
        if isinstance(e, ir.Neg):
            return self.unit_of(e.arg, span)
        if isinstance(e, ir.BinOp):
            a, b = self.unit_of(e.left, span), self.unit_of(e.right, span)
            if e.op not in "+-":
                return None
            if a is not None and b is not None and a != b:
                self.error(e.span, f"'{e.op}' of values in different units: {a} and {b}")
                return None
            return a if a is not None else b
        if isinstance(e, ir.Call):
            if e.fn in ("abs", "time_mean", "time_max", "time_min"):
                return self.unit_of(e.args[0], span)
            if e.fn in ("min", "max", "clip") or e.fn in COMPARISONS:
                units = {u for u in (self.unit_of(a, span) for a in e.args) if u is not None}
                if len(units) > 1:
                    self.error(e.span, f"'{e.fn}' of values in different units: {', '.join(sorted(units))}")
                    return None
                return None if e.fn in COMPARISONS else next(iter(units), None)
        return None

    def resolve_expect(self, d: ir.ExpectDecl) -> ir.ExpectDecl:
        """``d`` with its expressions resolved and its names checked (the search box needs the
        ordered steps: :meth:`finish_expect`)."""
        reads: set[str] = set()
        left = self.resolve(d.left, reads) if d.left is not None else None
        right = self.resolve(d.right, reads) if d.right is not None else None
        if left is not None and right is not None and d.left is not None and d.right is not None:
            a, b = self.unit_of(left, d.left.span), self.unit_of(right, d.right.span)
            if a is not None and b is not None and a != b:
                self.error(d.span, f"the two sides of '{d.ident.name}' have different units: {a} and {b}")
        if d.kind in ("covers", "fires"):
            assert d.block is not None
            block = self.decls.get(d.block.name)
            if not isinstance(block, ir.FisDecl | ir.FactorDecl | ir.MatrixDecl):
                blocks = [n for n, x in self.decls.items() if isinstance(x, ir.FisDecl | ir.FactorDecl | ir.MatrixDecl)]
                self.error(d.block.span, f"'{d.block.name}' is not a fis, factor or matrix"
                           f"{did_you_mean(d.block.name, blocks)}")
            elif d.kind == "covers":
                assert d.var is not None
                names = ([block.row_scale.name, block.col_scale.name] if isinstance(block, ir.MatrixDecl)
                         else [i.ident.name for i in block.inputs])
                if d.var.name not in names:
                    self.error(d.var.span, f"'{d.block.name}' has no input '{d.var.name}'{did_you_mean(d.var.name, names)}")
        if d.kind == "same" and d.other is not None:
            other = Path(d.span.file).parent / d.other
            if not other.is_file():
                self.error(d.span, f"'same ... as' names '{d.other}', which is not a file ({_display_path(other)})")
        if d.tolerance is not None and not d.tolerance >= 0:
            self.error(d.span, f"tolerance must be >= 0, got {d.tolerance:g}")
        for name, _ in d.point:
            self.value_kind(name)
        for c in d.region:
            self.value_kind(c.ident)
            if not c.lo <= c.hi:
                self.error(c.span, f"empty range [{c.lo:g}, {c.hi:g}]")
        if d.kind == "monotone" and d.var is not None:
            self.value_kind(d.var)
        return ir.ExpectDecl(d.ident, d.kind, left, d.op, right, d.var, d.increasing, d.block, d.other, d.point,
                             d.tolerance, d.region, d.span)

    def value_kind(self, ident: ir.Ident) -> str | None:
        """'signal' or 'param' for a name a property may set or search; reports others."""
        decl = self.decls.get(ident.name)
        if not isinstance(decl, ir.SignalDecl | ir.ParamDecl) and ident.name in self.signals_used:
            return "signal"  # implied by a root matrix's scale (Table I alone reads `likelihood`)
        if isinstance(decl, ir.SignalDecl):
            if ident.name not in self.signals_used:
                self.signals_used.append(ident.name)
            return "signal"
        if isinstance(decl, ir.ParamDecl):
            return "param"
        choices = [n for n, x in self.decls.items() if isinstance(x, ir.SignalDecl | ir.ParamDecl)]
        self.error(ident.span, f"'{ident.name}' is not a signal or param{did_you_mean(ident.name, choices)}")
        return None

    def finish_expect(self, d: ir.ExpectDecl, steps: list[ir.Step]) -> ir.Expectation:
        """The checked property: its search box (every signal's and param's range, narrowed by
        the region) and the values every search tries first."""
        params = tuple(x for x in self.decls.values() if isinstance(x, ir.ParamDecl))
        full, _ = search_box(steps, self.signals_used, params)
        region: dict[str, tuple[float, float]] = {}
        for c in d.region:
            if c.ident.name not in full:
                continue  # not a signal or param: reported by resolve_expect
            lo, hi = full[c.ident.name]
            lo, hi = max(lo, c.lo), min(hi, c.hi)
            if lo > hi:
                self.error(c.span, f"'{c.ident.name}' cannot satisfy this: its range is "
                           f"[{full[c.ident.name][0]:g}, {full[c.ident.name][1]:g}]")
                continue
            region[c.ident.name] = (lo, hi)
        box, breakpoints = search_box(steps, self.signals_used, params, region)
        point = tuple((n.name, v) for n, v in d.point)
        if d.point:
            reads = _signal_reads(steps)
            needed = [s for e in (d.left, d.right) if e is not None for s in _expr_signals(e, reads)]
            missing = [s for s in dict.fromkeys(needed) if s not in dict(point)]
            if missing:
                self.error(d.span, f"the example does not give {', '.join(missing)}, which "
                           f"'{d.ident.name}' depends on")
        other = None if d.other is None else str(Path(d.span.file).parent / d.other)
        var = d.var.name if d.var is not None and d.kind == "monotone" else None
        if d.kind == "covers" and d.block and d.var:  # the key of the block's input
            sep = ":" if isinstance(self.decls.get(d.block.name), ir.MatrixDecl) else "."
            var = f"{d.block.name}{sep}{d.var.name}"
        tolerance = d.tolerance if d.tolerance is not None else DEFAULT_TOLERANCE
        return ir.Expectation(d.ident.name, d.kind, d.left, d.op, d.right, var, d.increasing,
                              d.block.name if d.block else None, other, point, tolerance,
                              tuple((k, *v) for k, v in box.items()), tuple(breakpoints.items()), d.span)


    # -- ordering
    def order(self) -> list[ir.Step]:
        provides: dict[str, int] = {}
        for i, (step, _) in enumerate(self.steps):
            for key in _provided(step):
                provides[key] = i
        state = [0] * len(self.steps)  # 0 new, 1 on the path, 2 done
        out: list[ir.Step] = []
        path: list[int] = []

        def visit(i: int) -> None:
            if state[i] == 2:
                return
            if state[i] == 1:
                cyc = path[path.index(i) :] + [i]
                names = " -> ".join(_step_name(self.steps[j][0]) for j in cyc)
                # Point at the reference through which the first step reads the next one.
                nxt = set(_provided(self.steps[cyc[1]][0]))
                span = _read_span(self.steps[i][0], nxt) or self.steps[i][0].span
                if len(cyc) == 2:
                    self.error(span, f"dependency cycle: '{_step_name(self.steps[i][0])}' reads its own value")
                else:
                    self.error(span, f"dependency cycle: {names} (each reads an output of the next)")
                return
            state[i] = 1
            path.append(i)
            for key in sorted(self.steps[i][1]):
                if key in provides:
                    visit(provides[key])
            path.pop()
            state[i] = 2
            out.append(self.steps[i][0])

        for i in range(len(self.steps)):
            visit(i)
        return out

    # -- driver
    def run(self) -> ir.Model:
        self.collect()
        root_decls = {id(d) for m in self.modules if m.file == self.root_file for d in m.decls}
        used_matrices = {(d.via[0].name if d.via else DEFAULT_MATRIX) for d in self.decls.values()
                         if isinstance(d, ir.FactorDecl)}
        risk: str | None = None
        objective: ir.ObjectiveDecl | None = None
        factors: list[ir.FactorInfo] = []
        for name, d in list(self.decls.items()):
            if isinstance(d, ir.ScaleDecl):
                self.check_scale(d)
            elif isinstance(d, ir.ParamDecl):
                self.check_param(d)
            elif isinstance(d, ir.SignalDecl):
                self.units[name] = d.unit
            elif isinstance(d, ir.LetDecl):
                self.check_let(d)
            elif isinstance(d, ir.FisDecl):
                self.check_fis(d)
            elif isinstance(d, ir.MatrixDecl):
                ok = self.check_matrix(d)
                # A matrix of the file being evaluated that no factor uses is an output of its
                # own, read from signals named after its scales (Table I alone); otherwise
                # matrices only serve factors.
                if ok and id(d) in root_decls and name not in used_matrices:
                    binds = []
                    for s in (d.row_scale, d.col_scale):
                        if s.name not in self.signals_used:
                            self.signals_used.append(s.name)
                        binds.append(ir.Var(s.name, "signal", s.span))
                    self.steps.append((self.matrix_step(d, name, binds[0], binds[1], name), set()))
                    self.outputs.append(name)
            elif isinstance(d, ir.FactorDecl):
                self.check_factor(d)
                factors.append(ir.FactorInfo(name, d.kind, d.label, tuple(i.name for i in d.severity_levels), d.span))
        for name, d in self.decls.items():
            if isinstance(d, ir.RiskDecl):
                if risk is not None:
                    self.error(d.ident.span, "a model has one global risk; this is the second")
                risk = self.check_risk(d)
        for name, d in self.decls.items():
            if isinstance(d, ir.ObjectiveDecl):
                if objective is not None:
                    self.error(d.ident.span, "a model has one objective; this is the second")
                objective = self.check_objective(d)
        constraints = [self.check_require(d) for d in self.decls.values() if isinstance(d, ir.RequireDecl)]
        # Properties are checked and run with the file that declares them, not with every file
        # that uses it: a used file's names (a matrix that is only an output at its root) and
        # its search box may differ there.
        expects = [self.resolve_expect(d) for m in self.modules if m.file == self.root_file
                   for d in m.decls if isinstance(d, ir.ExpectDecl)]
        steps = self.order()
        constraints = [_with_indirect_signals(c, steps) for c in constraints]
        expectations = [self.finish_expect(d, steps) for d in expects]
        params = tuple(d for d in self.decls.values() if isinstance(d, ir.ParamDecl))
        return ir.Model(self.root_file, tuple(self.signals_used), params, tuple(steps), tuple(self.outputs),
                        tuple(factors), risk, objective, tuple(sorted(self.units.items())),
                        tuple(n for n, d in self.decls.items() if isinstance(d, ir.SignalDecl)),
                        tuple(constraints), tuple(expectations))



def search_box(steps: Iterable[ir.Step], signals: Iterable[str], params: Iterable[ir.ParamDecl],
               region: Mapping[str, tuple[float, float]] | None = None
               ) -> tuple[dict[str, tuple[float, float]], dict[str, tuple[float, ...]]]:
    """Where a property search draws each signal and param, and the values it tries first.

    A signal's range is the hull of the ranges of the inputs that read it directly
    (:data:`DEFAULT_SIGNAL_RANGE` if none does); a param's is its declared range. ``region``
    replaces ranges (a property's ``when``, already intersected with them). The values tried
    first are the range ends, the breakpoints of the terms of those inputs, and a param's
    default, within the range.
    """
    ranges: dict[str, tuple[float, float]] = {}
    points: dict[str, set[float]] = {}
    for step in steps:
        if not isinstance(step, ir.FisStep):
            continue
        for inp in step.inputs:
            if isinstance(inp.binding, ir.Var) and inp.binding.kind in ("signal", "param"):
                name = inp.binding.key
                lo, hi = ranges.get(name, (inp.lo, inp.hi))
                ranges[name] = (min(lo, inp.lo), max(hi, inp.hi))
                pts = points.setdefault(name, set())
                pts.update((inp.lo, inp.hi))
                for t in inp.terms:
                    pts.update(membership.breakpoints(t.mf.kind, t.mf.params))
    box: dict[str, tuple[float, float]] = {s: ranges.get(s, DEFAULT_SIGNAL_RANGE) for s in signals}
    for prm in params:
        box[prm.ident.name] = (prm.lo, prm.hi)
        points.setdefault(prm.ident.name, set()).update((prm.lo, prm.hi, prm.default))
    box.update(region or {})
    tried = {k: tuple(sorted({p for p in points.get(k, set()) | {lo, hi} if lo <= p <= hi}))
             for k, (lo, hi) in box.items()}
    return box, tried


def _has_aggregate(e: ir.Expr) -> bool:
    if isinstance(e, ir.Call):
        return e.fn.startswith("time_") or any(_has_aggregate(a) for a in e.args)
    if isinstance(e, ir.BinOp):
        return _has_aggregate(e.left) or _has_aggregate(e.right)
    if isinstance(e, ir.Neg):
        return _has_aggregate(e.arg)
    return False


def _step_exprs(step: ir.Step) -> Iterator[ir.Expr]:
    if isinstance(step, ir.FisStep):
        for i in step.inputs:
            yield i.binding
        for r in step.rules:
            for _, v in r.consequents:
                yield v
    elif isinstance(step, ir.LetStep):
        yield step.expr
    else:
        for k in step.levels:
            yield ir.Var(k, "output", step.span)


def _signal_reads(steps: list[ir.Step]) -> dict[str, list[str]]:
    """Value key -> the signals it is computed from, through every step it depends on."""
    reads: dict[str, list[str]] = {}
    for step in steps:  # in dependency order, so every read key is already known
        found: list[str] = []
        for e in _step_exprs(step):
            found.extend(_expr_signals(e, reads))
        for key in _provided(step):
            reads[key] = list(dict.fromkeys(found))
    return reads


def _expr_signals(e: ir.Expr, reads: dict[str, list[str]]) -> list[str]:
    out: list[str] = []
    for v in ir.expr_vars(e):
        out.extend([v.key] if v.kind == "signal" else reads.get(v.key, []))
    return list(dict.fromkeys(out))


def _with_indirect_signals(c: ir.Constraint, steps: list[ir.Step]) -> ir.Constraint:
    """``c`` with ``signals`` extended by those read through the outputs and lets it reads:
    a context (offline planning, online execution) must be able to compute all of them."""
    found = _expr_signals(c.margin, _signal_reads(steps))
    return ir.Constraint(c.name, c.op, c.per_sample, c.margin, c.violation, tuple(found), c.unit, c.span)


def check_context(model: ir.Model, available: Collection[str], context: str) -> list[Diagnostic]:
    """Errors for the constraints of ``model`` that read signals ``context`` cannot compute.

    Args:
        model: A checked model.
        available: The signals the context provides.
        context: What the context is, for the messages ("the offline planner").
    """
    out = []
    for c in model.constraints:
        missing = [s for s in c.signals if s not in available]
        if missing:
            out.append(Diagnostic("error", f"constraint '{c.name}' reads {', '.join(missing)}, which {context} "
                                  "cannot compute", c.span))
    return out


def _names(e: ir.Expr) -> Iterator[ir.Name | ir.Attr]:
    """The unresolved names (and ``block.output`` references) ``e`` reads."""
    if isinstance(e, ir.Name | ir.Attr):
        yield e
    elif isinstance(e, ir.Neg):
        yield from _names(e.arg)
    elif isinstance(e, ir.BinOp):
        yield from _names(e.left)
        yield from _names(e.right)
    elif isinstance(e, ir.Call):
        for a in e.args:
            yield from _names(a)


def _is_membership(e: ir.Expr) -> bool:
    """Whether an output term's value is a membership function: a call of a membership kind
    with numbers as arguments (anything else is a Takagi-Sugeno value)."""
    return isinstance(e, ir.Call) and e.fn in membership.KINDS and all(isinstance(a, ir.Num) for a in e.args)


def _arg_text(value: float | str) -> str:
    return f'"{value}"' if isinstance(value, str) else f"{value:g}"


def _kind_word(decl: ir.Decl) -> str:
    return {ir.ScaleDecl: "scale", ir.SignalDecl: "signal", ir.ParamDecl: "param", ir.LetDecl: "let",
            ir.FisDecl: "fis", ir.MatrixDecl: "matrix", ir.FactorDecl: "factor", ir.RiskDecl: "risk",
            ir.ObjectiveDecl: "objective", ir.RequireDecl: "constraint", ir.ExpectDecl: "property"}[type(decl)]


def _provided(step: ir.Step) -> list[str]:
    if isinstance(step, ir.FisStep):
        return [o.key for o in step.outputs]
    return [step.key]


def _read_span(step: ir.Step, keys: set[str]) -> Span | None:
    """Where ``step`` reads one of ``keys``, if it is written in its source."""
    def walk(e: ir.Expr) -> Span | None:
        if isinstance(e, ir.Var):
            return e.span if e.key in keys else None
        if isinstance(e, ir.BinOp):
            return walk(e.left) or walk(e.right)
        if isinstance(e, ir.Neg):
            return walk(e.arg)
        if isinstance(e, ir.Call):
            return next((s for s in map(walk, e.args) if s is not None), None)
        return None

    if isinstance(step, ir.FisStep):
        return next((s for s in (walk(i.binding) for i in step.inputs) if s is not None), None)
    if isinstance(step, ir.LetStep):
        return walk(step.expr)
    return None


def _step_name(step: ir.Step) -> str:
    return step.name if isinstance(step, ir.FisStep) else step.key


def _bare_sample(expr: ir.Expr) -> ir.Var | None:
    """The first per-sample value ``expr`` reads outside a time aggregate, if any."""
    if isinstance(expr, ir.Var):
        return expr if expr.kind != "param" else None
    if isinstance(expr, ir.Call):
        if expr.fn.startswith("time_"):
            return None
        return next((v for v in map(_bare_sample, expr.args) if v is not None), None)
    if isinstance(expr, ir.BinOp):
        return _bare_sample(expr.left) or _bare_sample(expr.right)
    if isinstance(expr, ir.Neg):
        return _bare_sample(expr.arg)
    return None


@dataclass(frozen=True, slots=True)
class CheckResult:
    """The outcome of checking a file: a model when there were no errors, and every
    diagnostic (errors and warnings) in source order."""

    model: ir.Model | None
    diagnostics: tuple[Diagnostic, ...]

    @property
    def errors(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.severity == "error")

    @property
    def warnings(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.severity == "warning")


def _sort_key(d: Diagnostic) -> tuple[str, int, int]:
    return (d.span.file, d.span.line, d.span.col) if d.span else ("", 0, 0)


def check_file(path: str | os.PathLike[str]) -> CheckResult:
    """Load and check a `.risk` file and its imports, collecting every diagnostic."""
    with no_gc():  # see riskdsl.lang.parse.no_gc: the same objects, the same collector passes
        return _check_file(path)


def _check_file(path: str | os.PathLike[str]) -> CheckResult:
    root = Path(path)
    diags: list[Diagnostic] = []
    modules = _load_modules(root, diags)
    if diags:
        return CheckResult(None, tuple(diags))
    checker = _Checker(modules, _display_path(safe_resolve(root)))
    model = checker.run()
    diags = sorted(checker.diags, key=_sort_key)
    has_errors = any(d.severity == "error" for d in diags)
    return CheckResult(None if has_errors else model, tuple(diags))


def load_model(path: str | os.PathLike[str]) -> ir.Model:
    """Load and check a `.risk` file; raise every error at once.

    Raises:
        RiskCheckError: A file does not parse or the model is invalid (every error at once).
    """
    result = check_file(path)
    if result.model is None:
        raise RiskCheckError(result.errors)
    return result.model
