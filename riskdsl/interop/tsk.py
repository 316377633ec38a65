"""The fuzzy engine that FuzzyLite's FLL, MATLAB's .fis and riskdsl's `fis` blocks share.

Importers (:mod:`riskdsl.interop.fll`, :mod:`riskdsl.interop.fis`) read a file into an
:class:`Engine`, settle what riskdsl states differently (:func:`settle_outputs`), print it as
`.risk` text (:func:`risk_text`: one `fis` block per group of outputs that one rule block
concludes with one defuzzifier) and check that text with riskdsl's own checker
(:func:`check_risk_text`). Exporters read blocks of a *checked* model (:func:`block_engine`: a
`fis`, or the blocks a factor or a matrix is lowered to) into an :class:`Engine` and print it in
their format.

An :class:`Engine` is always in riskdsl's terms: membership kinds and parameters as in
docs/language.md (with their ``height``), antecedents as :mod:`riskdsl.lang.ir` nodes
(:class:`~riskdsl.lang.ir.IsIdx` with its hedges, ``AndA``, ``OrA``, ``NotA``, ``Always``) whose
input indices are the engine's, and :class:`~riskdsl.lang.ir.IsOut` (FuzzyLite's chaining: a
condition on the degree the earlier rules gave an output's term) whose output indices are the
engine's; consequents ``(output, term, hedges)`` indices into the engine's outputs. An output is
Takagi-Sugeno (terms :class:`OutTerm`: an affine function of the inputs or an expression over
them and the outputs before it), Tsukamoto or Mamdani (membership terms :class:`Term`; a Mamdani
output's may be ``fn``, an expression of the output's own value).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

from riskdsl.lang import ir
from riskdsl.lang.errors import Diagnostic, RiskDslError, Span, did_you_mean, register_source

__all__ = [
    "AST", "Block", "Engine", "ImportError_", "Input", "Issues", "OutTerm", "Output", "Rule", "Term", "Translation",
    "block_engine", "check_risk_text", "display_path", "fmt", "read_source", "risk_text", "settle_outputs",
]

NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

# Words that cannot be a name everywhere a .risk file needs one: `not` and `always` may start a
# rule and `weight` may end the rule before, so an input called so cannot start a rule; a term
# called `any` would read as `x is any` (docs/language.md, lexical rules).
RESERVED = frozenset({"not", "always", "weight", "any"})

#: riskdsl's hedges (docs/language.md), FuzzyLite's names.
HEDGES = ("not", "very", "somewhat", "extremely", "seldom")
#: The membership kinds a Tsukamoto output may have (monotone, with an inverse).
TSUKAMOTO_KINDS = ("ramp", "sigmoid", "sshape", "zshape", "concave", "arc")
MAMDANI = ir.MAMDANI

# An expression: ("num", v) | ("in", i) | ("out", k) | ("neg", a) | ("bin", op, a, b) with op in
# + - * / ^ | ("call", fn, (args...)) with fn a riskdsl function. ("out", k) is engine output k's
# value: in a Takagi-Sugeno value, an output declared before the value's own (FuzzyLite
# defuzzifies them in turn); in a Mamdani output's fn term, the output itself (FuzzyLite's x).
AST = tuple[Union[str, float, int, "AST", tuple["AST", ...]], ...]


# --------------------------------------------------------------------------- the engine


@dataclass
class Term:
    """A membership term ``kind(params) [height h]`` (an input's, a Mamdani or Tsukamoto output's);
    kind ``fn`` (a Mamdani output's, FuzzyLite's Function term) has no params and ``expr``, an
    :data:`AST` reading the output itself as ``("out", k)`` and numbers."""

    name: str
    kind: str
    params: tuple[float, ...]
    span: Span | None = None
    height: float = 1.0
    expr: AST | None = None


@dataclass
class Input:
    """An engine input (a FuzzyLite input variable, a MATLAB input)."""

    name: str
    lo: float
    hi: float
    terms: list[Term]
    doc: str = ""
    span: Span | None = None
    binding: str = ""  # export: the .risk binding, when it is not a signal of the input's name


@dataclass
class OutTerm:
    """A Takagi-Sugeno output term: ``const + sum(coeffs[i] * input_i)`` (a constant when every
    coefficient is 0), or ``expr`` (an :data:`AST`) when it is not affine."""

    name: str
    coeffs: tuple[float, ...]
    const: float
    span: Span | None = None
    expr: AST | None = None

    @property
    def constant(self) -> bool:
        return self.expr is None and not any(self.coeffs)

    def reads(self) -> set[int]:
        if self.expr is not None:
            return set(ast_inputs(self.expr))
        return {i for i, c in enumerate(self.coeffs) if c}

    def reads_outputs(self) -> list[int]:
        return ast_outputs(self.expr) if self.expr is not None else []


@dataclass
class Output:
    """An engine output.

    ``kind``: 'tsk' (terms), 'tsukamoto' or 'mamdani' (mterms). ``default`` is its value where no
    rule fires (NaN allowed). ``locked``: the crisp value is clipped to ``[lo, hi]`` (FuzzyLite's
    ``lock-range: true``; riskdsl's outputs unless ``unclipped``; MATLAB never). ``defuzz``,
    ``resolution`` (Mamdani) and ``aggregation`` (Mamdani; FuzzyLite's grouping otherwise) are
    the output's, as FuzzyLite has them.
    """

    name: str
    lo: float
    hi: float
    default: float
    terms: list[OutTerm]
    locked: bool = True
    span: Span | None = None
    default_span: Span | None = None
    kind: str = "tsk"
    mterms: list[Term] = field(default_factory=list)
    defuzz: str = "wtaver"
    resolution: int = 1000
    aggregation: str = "max"

    def term_names(self) -> list[str]:
        return [t.name for t in self.mterms] if self.kind != "tsk" else [t.name for t in self.terms]


@dataclass
class Rule:
    antecedent: ir.Antecedent
    consequents: list[tuple[int, int, tuple[str, ...]]]  # (engine output, term, hedges as written)
    weight: float = 1.0
    span: Span | None = None


@dataclass
class Block:
    """A rule block: which outputs it concludes and how; one riskdsl `fis` block."""

    name: str
    outputs: list[int]
    rules: list[Rule]
    and_op: str = "prod"
    or_op: str = "probor"
    implication: str = "min"
    activation: ir.Activation = ir.Activation()
    span: Span | None = None

    def defuzz(self, e: Engine) -> str:
        return e.outputs[self.outputs[0]].defuzz if self.outputs else "wtaver"


@dataclass
class Engine:
    name: str
    inputs: list[Input]
    outputs: list[Output]
    blocks: list[Block] = field(default_factory=list)
    span: Span | None = None
    notes: list[str] = field(default_factory=list)  # export: comments for the file's header


@dataclass(frozen=True, slots=True)
class Translation:
    """What an import or an export produced: the text and the warnings on the way."""

    text: str
    warnings: tuple[Diagnostic, ...]


class ImportError_(RiskDslError):  # noqa: N801 - ImportError is Python's
    """A file cannot be translated (unsupported construct, malformed file); every problem, located."""


class Issues:
    """Errors and warnings found while translating; an error message is reported once, at its
    first place (the same unsupported hedge in twenty rules is one error)."""

    def __init__(self) -> None:
        self.errors: list[Diagnostic] = []
        self.warnings: list[Diagnostic] = []
        self._seen: set[str] = set()

    def error(self, span: Span | None, message: str, *, once: bool = True) -> None:
        if not once or message not in self._seen:
            self._seen.add(message)
            self.errors.append(Diagnostic("error", message, span))

    def warning(self, span: Span | None, message: str) -> None:
        if message not in self._seen:
            self._seen.add(message)
            self.warnings.append(Diagnostic("warning", message, span))

    def raise_errors(self) -> None:
        if self.errors:
            raise ImportError_(sorted(self.errors, key=_position))


def _position(d: Diagnostic) -> tuple[str, int, int]:
    return (d.span.file, d.span.line, d.span.col) if d.span else ("", 0, 0)


# --------------------------------------------------------------------------- small helpers


def fmt(x: float) -> str:
    """A number as the shortest text that reads back as the same float (integers without '.0')."""
    x = float(x)
    if not math.isfinite(x):
        return repr(x)
    if x == int(x) and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def display_path(path: str | os.PathLike[str]) -> str:
    """A path as riskdsl's messages show it: relative to the current folder when below it."""
    p = Path(os.path.abspath(path))
    rel = os.path.relpath(p)
    return p.as_posix() if rel.startswith("..") else Path(rel).as_posix()


def read_source(path: str | os.PathLike[str], limit: int = 16 * 1024 * 1024) -> tuple[str, str]:
    """``(display path, text)`` of a file to import; the text is registered for diagnostics.

    Raises:
        ImportError_: The file cannot be read (missing, not a regular file, too large, not UTF-8).
    """
    from riskdsl.lang.source import SourceError, UndecodableSource, decode_utf8, read_bytes

    shown = display_path(path)
    try:
        text = decode_utf8(read_bytes(os.fspath(path), limit))
    except UndecodableSource as err:
        register_source(shown, err.text)
        raise ImportError_([Diagnostic("error", str(err), Span(shown, err.line, err.col, err.line, err.col + 1))]) from None
    except SourceError as err:
        raise ImportError_(f"cannot read '{shown}': {err}") from None
    register_source(shown, text)
    return shown, text


def valid_name(raw: str, taken: set[str], fallback: str = "x") -> str:
    """``raw`` as a .risk name not in ``taken`` (which it joins): other characters become '_', a
    leading digit gets a '_' before it, a reserved word an '_' after it, a clash '_2', '_3', ..."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", raw) or fallback
    if name[0].isdigit():
        name = "_" + name
    if name in RESERVED:
        name += "_"
    base, n = name, 2
    while name in taken:
        name, n = f"{base}_{n}", n + 1
    taken.add(name)
    return name


def _string(text: str) -> str:
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{out}"'


def ast_inputs(a: AST, tag_read: str = "in") -> list[int]:
    """The inputs an expression reads, in order of first use (``tag_read="out"``: the outputs)."""
    out: list[int] = []

    def walk(n: AST) -> None:
        tag = n[0]
        if tag == tag_read:
            if n[1] not in out:
                out.append(int(n[1]))  # type: ignore[arg-type]
        elif tag == "neg":
            walk(n[1])  # type: ignore[arg-type]
        elif tag == "bin":
            walk(n[2])  # type: ignore[arg-type]
            walk(n[3])  # type: ignore[arg-type]
        elif tag == "call":
            for x in n[2]:  # type: ignore[union-attr]
                walk(x)  # type: ignore[arg-type]

    walk(a)
    return out


def ast_outputs(a: AST) -> list[int]:
    """The outputs an expression reads (``("out", k)``), in order of first use."""
    return ast_inputs(a, "out")


def ast_text(a: AST, names: list[str], outs: list[str] | None = None) -> str:
    """An expression in .risk syntax, parenthesised exactly where its tree needs it (``names``:
    the inputs', ``outs``: the outputs')."""
    return _ast(a, names, outs or [])[0]


def _ast(a: AST, names: list[str], outs: list[str]) -> tuple[str, int]:
    # Precedences of the .risk grammar: sum 1, product 2, unary minus 3, power 4, primary 5.
    tag = a[0]
    if tag == "num":
        v = float(a[1])  # type: ignore[arg-type]
        return (fmt(v), 5) if v >= 0 or math.isnan(v) else (f"-{fmt(-v)}", 3)
    if tag == "in":
        return names[int(a[1])], 5  # type: ignore[arg-type]
    if tag == "out":
        return outs[int(a[1])], 5  # type: ignore[arg-type]
    if tag == "neg":
        t, p = _ast(a[1], names, outs)  # type: ignore[arg-type]
        return f"-{t if p >= 3 else f'({t})'}", 3
    if tag == "call":
        return f"{a[1]}({', '.join(_ast(x, names, outs)[0] for x in a[2])})", 5  # type: ignore[union-attr, arg-type]
    op = str(a[1])
    (lt, lp), (rt, rp) = _ast(a[2], names, outs), _ast(a[3], names, outs)  # type: ignore[arg-type]
    if op in "+-":
        return f"{lt if lp >= 1 else f'({lt})'} {op} {rt if rp > 1 else f'({rt})'}", 1
    if op in "*/":
        return f"{lt if lp >= 2 else f'({lt})'} {op} {rt if rp >= 3 else f'({rt})'}", 2
    return f"{lt if lp >= 5 else f'({lt})'} ^ {rt if rp >= 3 else f'({rt})'}", 4


# --------------------------------------------------------------------------- ranges and defaults


def _nice(x: float, up: bool) -> float:
    """A short decimal at or beyond ``x`` (above it when ``up``), within about 1 % of |x|."""
    if x == 0 or not math.isfinite(x):
        return x
    step = 10.0 ** (math.floor(math.log10(abs(x))) - 1)
    v = (math.ceil if up else math.floor)(x / step) * step
    v = float(f"{v:.3g}")
    while (v < x) if up else (v > x):
        v += step if up else -step
        v = float(f"{v:.15g}")
    return v


def settle_outputs(e: Engine, issues: Issues, *, symmetric: bool, tool: str) -> None:
    """Give every output a range and a default riskdsl's checker accepts, with the same results.

    A clipped (locked) output keeps its range; its constants must lie inside it and its finite
    default is clipped into it (as FuzzyLite clips it). An unclipped output becomes `unclipped`;
    the checker wants a Takagi-Sugeno output's constants and its default inside its range, which
    means nothing for the value of an unclipped output, so the range of such an output is widened
    to hold them (outward to short decimals; ``symmetric``: about the same middle, which MATLAB's
    default is). A Mamdani output's range is its integration grid: it never changes.
    """
    for out in e.outputs:
        where = out.span
        if not out.lo < out.hi and (out.locked or out.kind == "mamdani"):
            issues.error(where, f"output '{out.name}' has the range [{fmt(out.lo)}, {fmt(out.hi)}]: riskdsl needs a "
                         "lower bound below the upper")
            continue
        if out.locked:
            for t in out.terms:
                if t.constant and not out.lo <= t.const <= out.hi:
                    issues.error(t.span, f"the constant {fmt(t.const)} of term '{t.name}' lies outside the locked range "
                                 f"[{fmt(out.lo)}, {fmt(out.hi)}] of output '{out.name}': riskdsl needs constants inside "
                                 "their output's range (not mapped)")
            if math.isfinite(out.default):
                out.default = min(max(out.default, out.lo), out.hi)
            continue
        need = [out.lo, out.hi] + [t.const for t in out.terms if t.constant]
        if math.isfinite(out.default):
            need.append(out.default)
        lo, hi = min(need), max(need)
        if out.kind == "mamdani":
            if lo < out.lo or hi > out.hi:
                issues.error(out.default_span or where, f"the default {fmt(out.default)} of output '{out.name}' lies "
                             f"outside its range [{fmt(out.lo)}, {fmt(out.hi)}], the grid of its defuzzifier: riskdsl "
                             "needs a default inside the range (not mapped)")
            continue
        if lo >= out.lo and hi <= out.hi and out.lo < out.hi:
            continue
        if symmetric:
            mid = out.lo / 2 + out.hi / 2
            half = max(mid - lo, hi - mid, 0.0)
            half = _nice(half, True) if half > 0 else 1.0
            a, b = mid - half, mid + half
            while a > lo:
                a = math.nextafter(a, -math.inf)
            while b < hi:
                b = math.nextafter(b, math.inf)
            new = (a, b)
        else:
            new = (out.lo if lo >= out.lo else _nice(lo, False), out.hi if hi <= out.hi else _nice(hi, True))
            if not new[0] < new[1]:
                new = (new[0] - 1.0, new[1] + 1.0)
        issues.warning(where, f"output '{out.name}': its range [{fmt(out.lo)}, {fmt(out.hi)}] is widened to "
                       f"[{fmt(new[0])}, {fmt(new[1])}] to hold its constants and default, as riskdsl's checker wants; "
                       f"{tool} does not clip it, nor does riskdsl (unclipped), so no value changes")
        out.lo, out.hi = new


# --------------------------------------------------------------------------- .risk text


_PREC = {ir.OrA: 1, ir.AndA: 2}


def antecedent_text(a: ir.Antecedent, inputs: list[Input], outputs: list[Output] | None = None) -> str:
    """An antecedent in .risk syntax: ``not`` tightest, then ``and``, then ``or``; parentheses
    keep the tree exactly as it is (a right operand of the same operator is parenthesised)."""
    return _ante(a, inputs, outputs or [])[0]


def proposition_text(a: ir.IsIdx | ir.IsOut, inputs: list[Input], outputs: list[Output] | None = None) -> str:
    if isinstance(a, ir.IsOut):
        assert outputs is not None
        out = outputs[a.output]
        name, term = out.name, out.term_names()[a.term]
    else:
        inp = inputs[a.input]
        name, term = inp.name, inp.terms[a.term].name
    words = (["not"] if a.negated else []) + list(a.hedges) + [term]
    return f"{name} is {' '.join(words)}"


def _ante(a: ir.Antecedent, inputs: list[Input], outputs: list[Output]) -> tuple[str, int]:
    if isinstance(a, ir.IsIdx | ir.IsOut):
        return proposition_text(a, inputs, outputs), 3
    if isinstance(a, ir.Always):
        return "always", 3
    if isinstance(a, ir.NotA):
        text, prec = _ante(a.arg, inputs, outputs)
        return f"not {text if prec == 3 else f'({text})'}", 3
    assert isinstance(a, ir.AndA | ir.OrA)
    prec = _PREC[type(a)]
    left, lp = _ante(a.left, inputs, outputs)
    right, rp = _ante(a.right, inputs, outputs)
    word = "and" if isinstance(a, ir.AndA) else "or"
    return f"{left if lp >= prec else f'({left})'} {word} {right if rp > prec else f'({right})'}", prec


def antecedent_inputs(a: ir.Antecedent) -> set[int]:
    if isinstance(a, ir.IsIdx):
        return {a.input}
    if isinstance(a, ir.NotA):
        return antecedent_inputs(a.arg)
    if isinstance(a, ir.AndA | ir.OrA):
        return antecedent_inputs(a.left) | antecedent_inputs(a.right)
    return set()


def chained(a: ir.Antecedent) -> list[ir.IsOut]:
    """The conditions on output terms (FuzzyLite's chaining) of an antecedent, left to right."""
    if isinstance(a, ir.IsOut):
        return [a]
    if isinstance(a, ir.NotA):
        return chained(a.arg)
    if isinstance(a, ir.AndA | ir.OrA):
        return chained(a.left) + chained(a.right)
    return []


def uses_connective(a: ir.Antecedent, kind: type) -> bool:
    if isinstance(a, kind):
        return True
    if isinstance(a, ir.NotA):
        return uses_connective(a.arg, kind)
    if isinstance(a, ir.AndA | ir.OrA):
        return uses_connective(a.left, kind) or uses_connective(a.right, kind)
    return False


def affine_text(t: OutTerm, inputs: list[Input], outputs: list[Output] | None = None) -> str:
    """``c1 * x1 + c2 * x2 + c0`` in the order FuzzyLite sums it (zero coefficients left out,
    a negative one written as a subtraction: the same float either way)."""
    if t.expr is not None:
        return ast_text(t.expr, [i.name for i in inputs], [o.name for o in outputs or []])
    parts: list[str] = []
    for c, inp in zip(t.coeffs, inputs):
        if c == 0:
            continue
        mag = f"{inp.name}" if abs(c) == 1 else f"{fmt(abs(c))} * {inp.name}"
        if not parts:
            parts.append(mag if c > 0 else f"-{mag}")
        else:
            parts.append(f"{'+' if c > 0 else '-'} {mag}")
    if not parts:
        return fmt(t.const)
    if t.const:
        parts.append(f"{'+' if t.const > 0 else '-'} {fmt(abs(t.const))}")
    return " ".join(parts)


def term_text(t: Term, outputs: list[Output] | None = None) -> str:
    height = f" height {fmt(t.height)}" if t.height != 1.0 else ""
    if t.expr is not None:  # fn(EXPR) of a Mamdani output (``outputs``: the engine's)
        return f"{t.name} = fn({ast_text(t.expr, [], [o.name for o in outputs or []])}){height}"
    return f"{t.name} = {t.kind}({', '.join(fmt(p) for p in t.params)}){height}"


def activation_text(a: ir.Activation) -> str | None:
    """The `activation = ...` value of a block (None: general, the default)."""
    if a.kind == "general":
        return None
    if a.kind in ("first", "last"):
        return f"{a.kind}({a.count})" if a.threshold == 0 else f"{a.kind}({a.count}, {fmt(a.threshold)})"
    if a.kind in ("highest", "lowest"):
        return f"{a.kind}({a.count})"
    if a.kind == "proportional":
        return "proportional"
    return f'threshold("{a.op}", {fmt(a.threshold)})'


def block_inputs(e: Engine, b: Block) -> list[int]:
    """The engine inputs a block declares: those its rules and its outputs' terms read (every
    input when the engine has one block), in the engine's order."""
    if len(e.blocks) == 1:
        return list(range(len(e.inputs)))
    used: set[int] = set()
    for r in b.rules:
        used |= antecedent_inputs(r.antecedent)
    for k in b.outputs:
        for t in e.outputs[k].terms:
            used |= t.reads()
    if b is e.blocks[0]:  # an input no block reads is kept in the first
        for i in range(len(e.inputs)):
            if not any(i in _reads(e, other) for other in e.blocks):
                used.add(i)
    if not used and e.inputs:
        used.add(0)
    return sorted(used)


def _reads(e: Engine, b: Block) -> set[int]:
    used: set[int] = set()
    for r in b.rules:
        used |= antecedent_inputs(r.antecedent)
    for k in b.outputs:
        for t in e.outputs[k].terms:
            used |= t.reads()
    return used


def risk_text(e: Engine, header: str) -> str:
    """The engine as a .risk file: one signal per input (same name), one `fis` block per block."""
    lines = [f"# {header}", "# docs/interop.md says how each construct maps.", ""]
    for inp in e.inputs:
        lines.append(f"signal {inp.name}" + (f" {_string(inp.doc)}" if inp.doc else ""))
    for b in e.blocks:
        lines += ["", f"fis {b.name} {{"]
        outs = [e.outputs[k] for k in b.outputs]
        defuzz = b.defuzz(e)
        mamdani = defuzz in MAMDANI
        settings = [("and", b.and_op, "prod"), ("or", b.or_op, "probor")]
        if mamdani:
            settings += [("implication", b.implication, "min"), ("aggregation", outs[0].aggregation, "max")]
        settings.append(("defuzz", defuzz, "wtaver"))
        for key, value, default in settings:
            if value != default:
                lines.append(f"  {key} = {value}")
        if mamdani and outs[0].resolution != 1000:
            lines.append(f"  resolution = {outs[0].resolution}")
        act = activation_text(b.activation)
        if act is not None:
            lines.append(f"  activation = {act}")
        for i in block_inputs(e, b):
            inp = e.inputs[i]
            lines.append(f"  input {inp.name} [{fmt(inp.lo)}, {fmt(inp.hi)}] = {inp.name} {{")
            for t in inp.terms:
                lines.append(f"    {term_text(t)}")
            lines.append("  }")
        for out in outs:
            clip = "" if out.locked else " unclipped"
            lines.append(f"  output {out.name} [{fmt(out.lo)}, {fmt(out.hi)}] default {fmt(out.default)}{clip} {{")
            if out.kind == "tsk":
                for ot in out.terms:
                    lines.append(f"    {ot.name} = {affine_text(ot, e.inputs, e.outputs)}")
            else:
                for t in out.mterms:
                    lines.append(f"    {term_text(t, e.outputs)}")
            lines.append("  }")
        lines.append("  rules {")
        for r in b.rules:
            cons = []
            for k, j, hedges in sorted(r.consequents):  # by output: the order says nothing in riskdsl
                out = e.outputs[k]
                cons.append(f"{out.name} is {' '.join([*hedges, out.term_names()[j]])}")
            weight = f" weight {fmt(r.weight)}" if r.weight != 1.0 else ""
            lines.append(f"    {antecedent_text(r.antecedent, e.inputs, e.outputs)} => {', '.join(cons)}{weight}")
        lines += ["  }", "}"]
    lines.append("")
    return "\n".join(lines)


def check_risk_text(text: str) -> ir.Model:
    """Check imported text with riskdsl's own checker (in a private temporary folder).

    Raises:
        ImportError_: The checker rejects it, which is a bug of the importer: it says so.
    """
    from riskdsl.lang.check import check_file

    with tempfile.TemporaryDirectory(prefix="riskdsl-import-") as tmp:
        path = Path(tmp) / "imported.risk"
        path.write_text(text, encoding="utf-8")
        result = check_file(path)
    if result.model is None:
        raise ImportError_([Diagnostic("error", "riskdsl's checker rejects the imported text (a bug of the "
                                       "importer; please report it):", None), *result.errors])
    return result.model


def finish_import(e: Engine, issues: Issues, header: str) -> Translation:
    """Print and check: what both importers end with."""
    issues.raise_errors()
    text = risk_text(e, header)
    check_risk_text(text)
    return Translation(text, tuple(issues.warnings))


def name_scopes(e: Engine, issues: Issues, file_stem: str) -> None:
    """Make every name of an imported engine a valid, unique .risk name (a warning per change):
    inputs are also signals (global names), block names must differ from them and each other,
    output names are unique in the engine (FuzzyLite's are)."""
    clashes: dict[tuple[str, str], tuple[Span | None, list[str]]] = {}

    def rename(old: str, taken: set[str], span: Span | None, what: str, fallback: str) -> str:
        new = valid_name(old, taken, fallback)
        if new == old:
            return new
        if NAME_RE.match(old) and old not in RESERVED:  # a second thing of the same name
            clashes.setdefault((what, old), (span, []))[1].append(new)
        else:
            issues.warning(span, f"{what} '{old}' is named '{new}' in riskdsl (names are ASCII letters, digits and "
                           "'_', not starting with a digit; 'not', 'always', 'weight' and 'any' are taken)")
        return new

    names: set[str] = set()
    for inp in e.inputs:
        inp.name = rename(inp.name, names, inp.span, "input", "x")
    for out in e.outputs:
        out.name = rename(out.name, names, out.span, "output", "y")
    for inp in e.inputs:
        seen: set[str] = set()
        for t in inp.terms:
            t.name = rename(t.name, seen, t.span, f"input '{inp.name}'", "t")
    for out in e.outputs:
        seen = set()
        for ot in out.terms:
            ot.name = rename(ot.name, seen, ot.span, f"output '{out.name}'", "t")
        for mt in out.mterms:
            mt.name = rename(mt.name, seen, mt.span, f"output '{out.name}'", "t")
    taken = {i.name for i in e.inputs}
    stem = e.name or file_stem or "engine"
    if len(e.blocks) == 1:
        e.blocks[0].name = rename(stem, taken, e.span, "engine", "engine")
    else:
        for n, b in enumerate(e.blocks, 1):
            b.name = rename(b.name or f"{stem}_{n}", taken, b.span, "rule block", "block")
    for (what, old), (span, news) in clashes.items():
        if what in ("engine", "rule block"):
            issues.warning(span, f"the {what} '{old}' is named '{news[0]}' in riskdsl: an input (a signal) or another "
                           "block has its name")
        elif what in ("input", "output"):
            issues.warning(span, f"a second {what} named '{old}' is named {', '.join(repr(n) for n in news)} in riskdsl")
        else:
            issues.warning(span, f"{what} has {len(news) + 1} terms named '{old}': rules read the first; the others are "
                           f"kept as {', '.join(repr(n) for n in news)}, which no rule reads")


# --------------------------------------------------------------------------- grouping FuzzyLite's rule blocks


def make_blocks(e: Engine, raw: list[Block], issues: Issues, tool: str) -> None:
    """riskdsl blocks from FuzzyLite-style rule blocks (each over any outputs): rule blocks that
    conclude a common output are joined (their operators, implication and activation must agree);
    a rule block's outputs are split by their defuzzifier (with resolution and aggregation), one
    `fis` block each; an output no rule concludes joins a block of its kind."""
    parent = list(range(len(raw)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[int, int] = {}
    for bi, b in enumerate(raw):
        for r in b.rules:
            for k, _, _ in r.consequents:
                if k in owner and find(owner[k]) != find(bi):
                    parent[find(bi)] = find(owner[k])
                owner.setdefault(k, bi)
    groups: dict[int, list[Block]] = {}
    for bi, b in enumerate(raw):
        groups.setdefault(find(bi), []).append(b)
    merged: list[Block] = []
    for members in groups.values():
        first = members[0]
        for other in members[1:]:
            for what, a, bb in (("implication", first.implication, other.implication),
                                ("activation", first.activation, other.activation)):
                if a != bb:
                    issues.error(other.span, f"rule blocks '{first.name}' and '{other.name}' conclude the same output "
                                 f"with different {what}s: riskdsl has one per block (not mapped)")
            if other.activation.kind != "general" or first.activation.kind != "general":
                issues.error(other.span, f"rule blocks '{first.name}' and '{other.name}' conclude the same output and "
                             "do not activate every rule (General): joined, they would not (not mapped)")
            for word, kind, attr in (("and", ir.AndA, "and_op"), ("or", ir.OrA, "or_op")):
                users = [m for m in members if any(uses_connective(r.antecedent, kind) for r in m.rules)]
                if len({getattr(m, attr) for m in users}) > 1:
                    issues.error(users[1].span, f"the rule blocks '{users[0].name}' and '{users[1].name}' conclude the "
                                 f"same output and join '{word}' with different operators: riskdsl has one per block "
                                 "(not mapped)")
        ops = {}
        for word, kind, attr in (("and", ir.AndA, "and_op"), ("or", ir.OrA, "or_op")):
            users = [m for m in members if any(uses_connective(r.antecedent, kind) for r in m.rules)]
            ops[attr] = getattr(users[0], attr) if users else getattr(Block("", [], []), attr)
        merged.append(Block(first.name if len(members) == 1 else "", [], [r for m in members for r in m.rules],
                            ops["and_op"], ops["or_op"], first.implication, first.activation, first.span))
    # Split each by its outputs' defuzzification.
    out_blocks: list[Block] = []

    def signature(k: int) -> tuple[str, str, int, str]:
        o = e.outputs[k]
        mam = o.defuzz in MAMDANI
        return (o.kind, o.defuzz, o.resolution if mam else 0, o.aggregation if mam else "")

    concluded: set[int] = set()
    for b in merged:
        sigs: dict[tuple[str, str, int, str], list[int]] = {}
        for r in b.rules:
            for k, _, _ in r.consequents:
                if k not in concluded:
                    concluded.add(k)
                    sigs.setdefault(signature(k), []).append(k)
        for n, (sig, outs) in enumerate(sigs.items()):
            rules = []
            for r in b.rules:
                cons = [c for c in r.consequents if c[0] in outs]
                if cons:
                    rules.append(Rule(r.antecedent, cons, r.weight, r.span))
                elif b.activation.kind != "general" and len(sigs) > 1:
                    issues.error(r.span, "this rule concludes none of the outputs of another defuzzifier of its rule "
                                 f"block, whose activation ({b.activation.kind}) counts every rule: riskdsl has one "
                                 "defuzzifier per block (not mapped)")
            name = b.name if len(sigs) == 1 else (f"{b.name}_{sig[1]}" if b.name else "")
            out_blocks.append(Block(name, sorted(outs), rules, b.and_op, b.or_op, b.implication, b.activation, b.span))
    def reads(b: Block, k: int) -> bool:  # whether block b's rules or values read output k
        return any(c.output == k for r in b.rules for c in chained(r.antecedent)) or any(
            k in t.reads_outputs() for o in b.outputs for t in e.outputs[o].terms)

    for k in range(len(e.outputs)):
        if k in concluded:
            continue
        fits = [b for b in out_blocks if signature(b.outputs[0]) == signature(k)]
        home = next((b for b in fits if reads(b, k)), fits[0] if fits else None)
        if home is None:
            issues.error(e.outputs[k].span, f"output '{e.outputs[k].name}' is concluded by no rule and no block has "
                         "its defuzzifier: a riskdsl block needs rules (not mapped)")
        else:
            home.outputs = sorted([*home.outputs, k])
    for b in out_blocks:
        _check_reads(e, b, issues, tool)
        if b.defuzz(e) in MAMDANI and b.implication == "none":
            issues.error(b.span, f"the rule block{f' {b.name!r}' if b.name else ''} concludes a Mamdani output and has "
                         f"no implication ({tool} fails on it)")
    if not out_blocks:
        issues.error(e.span, "the engine has no rule that concludes an output")
    e.blocks = out_blocks


def _check_reads(e: Engine, b: Block, issues: Issues, tool: str) -> None:
    """A riskdsl condition reads the terms of its own block's outputs, under General activation;
    a riskdsl value reads its block's outputs declared before its own (the importers check the
    order and the kinds): what a block of an imported engine cannot say is an error here."""
    def why(k: int) -> str:
        o, mine = e.outputs[k], e.outputs[b.outputs[0]]
        if (o.kind, o.defuzz, o.resolution, o.aggregation) != (mine.kind, mine.defuzz, mine.resolution, mine.aggregation):
            return (f"'{o.name}' is a {o.kind} output with {o.defuzz}" + (f" {o.resolution}, aggregation "
                    f"{o.aggregation}" if o.kind == "mamdani" else "") + f"; this block's outputs are {mine.kind} "
                    f"with {mine.defuzz}" + (f" {mine.resolution}, aggregation {mine.aggregation}"
                                             if mine.kind == "mamdani" else ""))
        return f"'{o.name}' is concluded in another rule block, which concludes no output of this one"

    for r in b.rules:
        for c in chained(r.antecedent):
            o = e.outputs[c.output]
            if c.output not in b.outputs:
                issues.error(c.span, f"the condition reads output '{o.name}', which lands in another riskdsl block "
                             f"than this rule ({why(c.output)}; riskdsl has one defuzzifier per block and joins the "
                             "rule blocks that conclude a common output): a condition reads the terms of its own "
                             "block's outputs (not mapped)")
            elif b.activation.kind != "general":
                issues.error(c.span, f"the condition reads output '{o.name}' (the degrees the rules before it gave its "
                             f"terms) in a rule block whose activation is {b.activation.kind}: {tool} computes every "
                             "rule's degree there before any rule concludes, and riskdsl reads earlier conclusions "
                             "under General activation only (not mapped)")
    for k in b.outputs:
        for t in e.outputs[k].terms:
            for m in t.reads_outputs():
                if m not in b.outputs:
                    issues.error(t.span, f"term '{t.name}' of output '{e.outputs[k].name}' reads output "
                                 f"'{e.outputs[m].name}', which lands in another riskdsl block ({why(m)}): a riskdsl "
                                 "value reads the outputs of its own block (not mapped)")


# --------------------------------------------------------------------------- export: blocks of a model


def _module_texts(model: ir.Model) -> list[ir.Module]:
    """The parsed files of ``model``: its root and every file it uses, as they were checked
    (the checker registered their text), else as they are now."""
    from riskdsl.lang import errors
    from riskdsl.lang.parse import parse_text
    from riskdsl.lang.source import MAX_MODEL_BYTES, decode_utf8, read_bytes, safe_resolve

    out: list[ir.Module] = []
    seen: set[str] = set()
    todo = [model.file]
    while todo:
        shown = todo.pop()
        if shown in seen:
            continue
        seen.add(shown)
        text = errors._SOURCES.get(shown)  # noqa: SLF001 - the text the checker read
        if text is None:
            text = decode_utf8(read_bytes(shown, MAX_MODEL_BYTES))
        module = parse_text(text, shown)
        out.append(module)
        for d in module.decls:
            if isinstance(d, ir.UseDecl):
                todo.append(display_path(safe_resolve(Path(shown).parent / d.path)))
    return out


class _NotAffine(Exception):
    pass


Lookup = Callable[[ir.Expr], tuple[int | None, float | None]]


def _affine(e: ir.Expr, lookup: Lookup, n: int) -> tuple[list[float], float]:
    """``e`` as (coefficients per input, constant); raises _NotAffine when it is not affine in
    the inputs. ``lookup`` maps a name to (input index, None) or (None, value)."""
    if isinstance(e, ir.Num):
        return [0.0] * n, e.value
    if isinstance(e, ir.Name | ir.Var | ir.Attr):
        idx, value = lookup(e)
        if idx is not None:
            c = [0.0] * n
            c[idx] = 1.0
            return c, 0.0
        if value is None:
            raise _NotAffine
        return [0.0] * n, value
    if isinstance(e, ir.Neg):
        c, k = _affine(e.arg, lookup, n)
        return [-x for x in c], -k
    if isinstance(e, ir.BinOp):
        (lc, lk), (rc, rk) = _affine(e.left, lookup, n), _affine(e.right, lookup, n)
        if e.op == "+":
            return [a + b for a, b in zip(lc, rc)], lk + rk
        if e.op == "-":
            return [a - b for a, b in zip(lc, rc)], lk - rk
        if e.op == "*":
            if not any(lc):
                return [lk * b for b in rc], lk * rk
            if not any(rc):
                return [a * rk for a in lc], lk * rk
            raise _NotAffine
        if e.op == "/":
            if any(rc) or rk == 0:
                raise _NotAffine
            return [a / rk for a in lc], lk / rk
        if any(lc) or any(rc):  # ^
            raise _NotAffine
        try:
            power = lk ** rk
        except (OverflowError, ZeroDivisionError):
            raise _NotAffine from None
        if not isinstance(power, float | int):  # a negative base to a fractional power
            raise _NotAffine
        return [0.0] * n, float(power)
    if isinstance(e, ir.Call):
        args = [_affine(a, lookup, n) for a in e.args]
        if any(any(c) for c, _ in args):
            raise _NotAffine
        vals = [k for _, k in args]
        fns: dict[str, Callable[..., float]] = {"abs": abs, "sqrt": math.sqrt, "exp": math.exp, "log": math.log,
                                                "min": min, "max": max, "clip": lambda x, a, b: min(max(x, a), b)}
        if e.fn not in fns:
            raise _NotAffine
        try:
            return [0.0] * n, float(fns[e.fn](*vals))
        except (ValueError, OverflowError):
            raise _NotAffine from None
    raise _NotAffine


def _expr_ast(e: ir.Expr, lookup: Lookup, outs: dict[str, int] | None = None) -> AST:
    """``e`` as an :data:`AST` over the inputs (params by their default) and the outputs whose
    keys ``outs`` maps to engine outputs; _NotAffine when it reads anything else."""
    if isinstance(e, ir.Num):
        return ("num", e.value)
    if isinstance(e, ir.Name | ir.Var | ir.Attr):
        idx, value = lookup(e)
        if idx is not None:
            return ("in", idx)
        name = e.key if isinstance(e, ir.Var) else e.ident.name if isinstance(e, ir.Name) else ""
        if outs and name in outs:
            return ("out", outs[name])
        if value is None:
            raise _NotAffine
        return ("num", value)
    if isinstance(e, ir.Neg):
        return ("neg", _expr_ast(e.arg, lookup, outs))
    if isinstance(e, ir.BinOp):
        return ("bin", e.op, _expr_ast(e.left, lookup, outs), _expr_ast(e.right, lookup, outs))
    if isinstance(e, ir.Call):
        return ("call", e.fn, tuple(_expr_ast(a, lookup, outs) for a in e.args))
    raise _NotAffine


def _local_name(key: str) -> str:
    return key.split(":")[-1].split(".")[-1]


def _value_name(t: tuple[tuple[float, ...], float], taken: set[str]) -> str:
    coeffs, const = t
    if not any(coeffs):
        raw = "v" + fmt(const).replace("-", "m").replace(".", "_").replace("+", "")
    else:
        raw = "f1"
    return valid_name(raw, taken)


def block_names(model: ir.Model) -> list[str]:
    return [s.name for s in model.steps if isinstance(s, ir.FisStep)]


def _is_fis(step: ir.FisStep, decls: list[ir.FisDecl]) -> bool:
    return any(d.ident.name == step.name and d.span == step.span for d in decls)


def block_engine(model: ir.Model, block: str | None, issues: Issues, fmt_name: str) -> Engine:
    """Blocks of a checked model as one :class:`Engine` (see the module doc): ``block``, or the
    only block, or (None) every block when all are `fis` blocks whose inputs read signals.

    Names come from the source: a `fis` block's output terms keep theirs; the outputs of a
    factor (``likelihood``, ``severity``) and of a matrix (``level``) get one term per distinct
    value (``v0_25``). A param read by a consequent is replaced by its default, with a warning.

    Raises:
        ImportError_: No such block, several blocks that cannot be one engine and none chosen,
            inputs of one name that differ between blocks, or a consequent that reads more than
            the block's inputs.
    """
    steps = [s for s in model.steps if isinstance(s, ir.FisStep)]
    names = [s.name for s in steps]
    modules = _module_texts(model)
    fis_decls = [d for m in modules for d in m.decls if isinstance(d, ir.FisDecl)]
    if block is None:
        whole = len(steps) > 1 and all(_is_fis(s, fis_decls) for s in steps) and all(
            isinstance(fi.binding, ir.Var) and fi.binding.kind == "signal" for s in steps for fi in s.inputs)
        if len(steps) != 1 and not whole:
            listed = ", ".join(names) if names else "none"
            raise ImportError_(f"'{model.file}' has {len(steps)} blocks ({listed}): choose one with --block NAME "
                               "(a fis, a factor's likelihood and severity block FACTOR, its matrix FACTOR.level, or a "
                               "matrix)")
        chosen = steps
    else:
        if block not in names:
            raise ImportError_(f"'{model.file}' has no block '{block}'{did_you_mean(block, names)} (its blocks: "
                               f"{', '.join(names) or 'none'})")
        chosen = [steps[names.index(block)]]
    signals = {d.ident.name: d for m in modules for d in m.decls if isinstance(d, ir.SignalDecl)}
    params = {p.ident.name: p.default for p in model.params}
    used_params: dict[str, Span] = {}
    e = Engine("", [], [], [], chosen[0].span)
    where_input: dict[str, tuple[str, FisInputKey]] = {}
    for step in chosen:
        fis_decl = next((d for d in fis_decls if d.ident.name == step.name and d.span == step.span), None)
        index: list[int] = []
        for fi in step.inputs:
            terms = [Term(t.ident.name, t.mf.kind, t.mf.params, t.mf.span, float(getattr(t.mf, "height", 1.0)))
                     for t in fi.terms]
            name = _local_name(fi.key)
            doc, binding = "", ""
            if isinstance(fi.binding, ir.Var) and fi.binding.kind == "signal":
                sig = signals.get(fi.binding.key)
                doc = sig.doc if sig else ""
                if fi.binding.key != name:
                    binding = fi.binding.key
            else:
                binding = _expr_text(fi.binding)
            key: FisInputKey = (fi.lo, fi.hi, tuple((t.name, t.kind, t.params, t.height) for t in terms), binding)
            if name in where_input:
                other, okey = where_input[name]
                if okey != key:
                    issues.error(fi.span, f"input '{name}' of block '{step.name}' differs from the input '{name}' of "
                                 f"block '{other}' (range, terms or binding): one {fmt_name} engine has one input of "
                                 "a name (export the blocks one by one with --block)", once=False)
                index.append(next(i for i, x in enumerate(e.inputs) if x.name == name))
                continue
            where_input[name] = (step.name, key)
            index.append(len(e.inputs))
            e.inputs.append(Input(name, fi.lo, fi.hi, terms, doc, fi.span, binding))
        keys = {fi.key: index[i] for i, fi in enumerate(step.inputs)}
        local = {_local_name(fi.key): index[i] for i, fi in enumerate(step.inputs)}

        def lookup(x: ir.Expr, keys: dict[str, int] = keys, local: dict[str, int] = local) -> tuple[int | None, float | None]:
            if isinstance(x, ir.Var):
                if x.key in keys:
                    return keys[x.key], None
                if x.kind == "param" and x.key in params:
                    used_params.setdefault(x.key, x.span)
                    return None, params[x.key]
                return None, None
            if isinstance(x, ir.Name):
                if x.ident.name in local:
                    return local[x.ident.name], None
                if x.ident.name in params:
                    used_params.setdefault(x.ident.name, x.span)
                    return None, params[x.ident.name]
            return None, None

        out_keys = {key: len(e.outputs) + k for k, fo in enumerate(step.outputs)  # resolved and as written
                    for key in (fo.key, _local_name(fo.key))}

        def term_of(x: ir.Expr, what: str, name: str, span: Span | None,
                    out_keys: dict[str, int] = out_keys) -> OutTerm | None:
            n = len(e.inputs)
            try:
                c, k = _affine(x, lookup, n)
                if not all(math.isfinite(v) for v in (*c, k)):
                    issues.error(x.span, f"{what} has a coefficient that is not a finite number")
                    return None
                return OutTerm(name, tuple(c), k, span)
            except _NotAffine:
                pass
            try:
                return OutTerm(name, (0.0,) * n, 0.0, span, _expr_ast(x, lookup, out_keys))
            except _NotAffine:
                issues.error(x.span, f"{what} reads more than the block's inputs, params and outputs: {fmt_name} "
                             "consequents are functions of the engine's inputs and outputs (not mapped)")
                return None

        mamdani = step.defuzz in MAMDANI
        first = len(e.outputs)
        by_value: list[dict[object, int]] = []
        by_span: list[dict[Span, int]] = []
        for fo in step.outputs:
            kind = "mamdani" if mamdani else ("tsukamoto" if fo.terms else "tsk")
            own = {"$y": len(e.outputs)}
            mterms = [Term(t.ident.name, t.mf.kind, t.mf.params, t.mf.span, float(getattr(t.mf, "height", 1.0)),
                           None if t.mf.expr is None else _expr_ast(t.mf.expr, lookup, own))
                      for t in fo.terms]
            e.outputs.append(Output(_local_name(fo.key), fo.lo, fo.hi, fo.default, [], fo.clip, fo.span, None, kind,
                                    mterms, step.defuzz, step.resolution, step.aggregation))
            by_value.append({})
            by_span.append({})
        if fis_decl is not None:  # the terms as declared, in order, with their names
            for k, od in enumerate(fis_decl.outputs):
                if e.outputs[first + k].kind != "tsk":
                    continue
                for td in od.terms:
                    ot = term_of(td.value, f"the value of term '{td.ident.name}' of output '{od.ident.name}'",
                                 td.ident.name, td.span)
                    if ot is None:
                        continue
                    by_span[k][td.value.span] = len(e.outputs[first + k].terms)
                    e.outputs[first + k].terms.append(ot)
        rules: list[Rule] = []
        for r in step.rules:
            cons: list[tuple[int, int, tuple[str, ...]]] = []
            for c, (k, value) in enumerate(r.consequents):
                out = e.outputs[first + k]
                j = by_span[k].get(value.span) if fis_decl is not None else None
                if j is None:
                    ot = term_of(value, f"the value {_expr_text(value)} of '{out.name}'", "", value.span)
                    if ot is None:
                        continue
                    form = (ot.coeffs, ot.const, ot.expr)
                    if form not in by_value[k]:
                        taken = {t.name for t in out.terms}
                        ot.name = _value_name((ot.coeffs, ot.const), taken) if ot.expr is None else valid_name("f1", taken)
                        by_value[k][form] = len(out.terms)
                        out.terms.append(ot)
                    j = by_value[k][form]
                cons.append((first + k, j, r.hedges[c] if r.hedges else ()))
            for k, j, hedges in r.fuzzy:
                cons.append((first + k, j, tuple(hedges)))
            if cons:
                rules.append(Rule(_reindex(r.antecedent, index, first), cons, r.weight, r.span))
        name = re.sub(r"[^A-Za-z0-9_]", "_", step.name)
        e.blocks.append(Block(name, list(range(first, len(e.outputs))), rules, step.and_op, step.or_op,
                              step.implication, step.activation, step.span))
    # Linear terms have one coefficient per engine input: pad those made before later inputs.
    for out in e.outputs:
        for t in out.terms:
            t.coeffs = t.coeffs + (0.0,) * (len(e.inputs) - len(t.coeffs))
    for p, span in used_params.items():
        issues.warning(span, f"param '{p}' is exported as its default {fmt(params[p])}: {fmt_name} consequents read "
                       "only the engine's inputs")
    issues.raise_errors()
    e.name = e.blocks[0].name if len(e.blocks) == 1 else re.sub(r"\W", "_", Path(model.file).stem)
    return e


FisInputKey = tuple[float, float, tuple[tuple[str, str, tuple[float, ...], float], ...], str]


def _reindex(a: ir.Antecedent, index: list[int], first: int) -> ir.Antecedent:
    """An antecedent of a block with the engine's input indices (and output indices: the
    block's outputs are the engine's from ``first`` on)."""
    if isinstance(a, ir.IsIdx):
        return ir.IsIdx(index[a.input], a.term, a.negated, a.span, tuple(getattr(a, "hedges", ())))
    if isinstance(a, ir.IsOut):
        return ir.IsOut(first + a.output, a.term, a.negated, a.span, a.hedges)
    if isinstance(a, ir.NotA):
        return ir.NotA(_reindex(a.arg, index, first), a.span)
    if isinstance(a, ir.AndA | ir.OrA):
        return type(a)(_reindex(a.left, index, first), _reindex(a.right, index, first), a.span)
    return a


def _expr_text(e: ir.Expr) -> str:
    """An expression in .risk syntax, for comments and messages (fully parenthesised)."""
    if isinstance(e, ir.Num):
        return fmt(e.value)
    if isinstance(e, ir.Var):
        return e.key
    if isinstance(e, ir.Name):
        return e.ident.name
    if isinstance(e, ir.Attr):
        return f"{e.block.name}.{e.field.name}"
    if isinstance(e, ir.Neg):
        return f"-{_expr_text(e.arg)}"
    if isinstance(e, ir.BinOp):
        return f"({_expr_text(e.left)} {e.op} {_expr_text(e.right)})"
    if isinstance(e, ir.Call):
        return f"{e.fn}({', '.join(_expr_text(a) for a in e.args)})"
    return "?"


# De Morgan dual pairs (t-norm, s-norm): FuzzyLite's and MATLAB's only negation is a term's.
DUALS = {("prod", "probor"), ("min", "max"), ("bounded", "bounded"), ("drastic", "drastic"),
         ("einstein", "einstein"), ("hamacher", "hamacher"), ("nilpotent", "nilpotent")}


def nnf(a: ir.Antecedent, and_op: str, or_op: str, negate: bool = False) -> ir.Antecedent:
    """``a`` with every ``not`` pushed onto a proposition or ``always`` (for formats whose only
    negation is a term's ``not``): double negations cancel, ``not (A and B)`` becomes ``not A or
    not B`` where the block's `and` and `or` are De Morgan duals (prod with probor, min with
    max, and the bounded, drastic, einstein, hamacher and nilpotent pairs).

    Raises:
        Undual: A negated ``and``/``or`` under operators that are not duals.
    """
    if isinstance(a, ir.IsIdx):
        return ir.IsIdx(a.input, a.term, a.negated != negate, a.span, tuple(getattr(a, "hedges", ())))
    if isinstance(a, ir.IsOut):
        return ir.IsOut(a.output, a.term, a.negated != negate, a.span, a.hedges)
    if isinstance(a, ir.Always):
        return ir.NotA(a, a.span) if negate else a
    if isinstance(a, ir.NotA):
        return nnf(a.arg, and_op, or_op, not negate)
    assert isinstance(a, ir.AndA | ir.OrA)
    left, right = nnf(a.left, and_op, or_op, negate), nnf(a.right, and_op, or_op, negate)
    if not negate:
        return type(a)(left, right, a.span)
    if (and_op, or_op) not in DUALS:
        raise Undual(a.span)
    return (ir.OrA if isinstance(a, ir.AndA) else ir.AndA)(left, right, a.span)


class Undual(Exception):
    def __init__(self, span: Span) -> None:
        self.span = span
        super().__init__()


def undual_message(fmt_name: str, and_op: str, or_op: str) -> str:
    return (f"'not' of a compound condition cannot be written in {fmt_name}, whose only negation is a term's 'not', "
            f"and with and = {and_op}, or = {or_op} (not De Morgan duals) it cannot be pushed onto the terms")


__all__ += ["DUALS", "HEDGES", "TSUKAMOTO_KINDS", "Undual", "affine_text", "antecedent_text", "ast_inputs",
            "ast_outputs", "ast_text", "chained",
            "block_inputs", "block_names", "finish_import", "make_blocks", "name_scopes", "nnf", "proposition_text",
            "term_text", "undual_message", "valid_name"]
