"""Intermediate representation of `.risk` programs.

Two layers, both frozen, slotted dataclasses that carry source spans:

* the **syntax tree** (``*Decl`` nodes, one per construct as written), produced by
  :mod:`riskdsl.lang.parse`;
* the **checked model** (:class:`Model`), produced by :mod:`riskdsl.lang.check`: every name
  resolved to a global key, factors and matrices lowered to Takagi-Sugeno-Kang blocks
  (:class:`FisStep`), steps in dependency order. Backends read only the checked model.

Expressions are shared: the parser builds :class:`Name` and :class:`Attr` references, the
checker replaces them with :class:`Var` nodes whose ``key`` names a value of the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Iterator
from typing import Literal

from riskdsl.lang.errors import Span

__all__ = [
    "Activation", "AndA", "Always", "Antecedent", "Attr", "BinOp", "Call", "Cond", "Consequent", "Constraint", "ExpectDecl", "Expectation", "Expr", "FactorDecl",
    "FactorInfo", "FisDecl", "FisInput", "FisOutput", "FisRule", "FisStep", "Ident", "InputDecl",
    "IsIdx", "IsOut", "IsTerm", "LetDecl", "LetStep", "MatrixDecl", "MatrixRow", "Membership", "Model", "Module",
    "Name", "Neg", "NotA", "Num", "ObjectiveDecl", "OrA", "OutputDecl", "OutTermDecl",
    "ParamDecl", "RequireDecl", "RiskDecl", "RiskStep", "Rule", "ScaleDecl", "Setting", "SignalDecl", "Span",
    "Step", "TermDecl", "UseDecl", "Var", "chained_terms", "expr_vars", "propositions", "used_terms", "TNORMS", "SNORMS", "DEFUZZIFIERS", "MAMDANI",
]


@dataclass(frozen=True, slots=True)
class Ident:
    """A name as written, with where it was written."""

    name: str
    span: Span


# --------------------------------------------------------------------------- expressions


@dataclass(frozen=True, slots=True)
class Num:
    value: float
    span: Span


@dataclass(frozen=True, slots=True)
class Name:
    """An unresolved reference to a signal, param, let or block-local input."""

    ident: Ident
    span: Span


@dataclass(frozen=True, slots=True)
class Attr:
    """An unresolved ``block.output`` reference (fuzzy trees)."""

    block: Ident
    field: Ident
    span: Span


@dataclass(frozen=True, slots=True)
class Var:
    """A resolved reference: ``key`` names a value of the checked model."""

    key: str
    kind: Literal["signal", "param", "let", "output", "input"]
    span: Span


@dataclass(frozen=True, slots=True)
class BinOp:
    op: Literal["+", "-", "*", "/", "^"]
    left: Expr
    right: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Neg:
    arg: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Call:
    """``abs``, ``sqrt``, ``exp``, ``log``, ``min``, ``max``, ``clip`` (and in objectives the
    time aggregates ``mean``, ``max``, ``min`` of one argument)."""

    fn: str
    args: tuple[Expr, ...]
    span: Span


Expr = Num | Name | Attr | Var | BinOp | Neg | Call

# --------------------------------------------------------------------------- syntax tree


@dataclass(frozen=True, slots=True)
class Membership:
    """A membership function ``kind(params...) [height H]``: ``height`` scales its degree.
    Kind ``"fn"`` (a Mamdani output's ``fn(EXPR)``, FuzzyLite's Function term) has no params:
    ``expr`` is its value, reading the output's value as ``Var("$y")`` and numbers only."""

    kind: str
    params: tuple[float, ...]
    span: Span
    height: float = 1.0
    expr: Expr | None = None


@dataclass(frozen=True, slots=True)
class TermDecl:
    ident: Ident
    mf: Membership
    span: Span
    height_span: Span | None = None  # the written `height H` number, for diagnostics


@dataclass(frozen=True, slots=True)
class ScaleDecl:
    ident: Ident
    lo: float
    hi: float
    terms: tuple[TermDecl, ...]
    span: Span
    range_span: Span | None = None  # the `[lo, hi]` as written, for diagnostics


@dataclass(frozen=True, slots=True)
class UseDecl:
    path: str
    span: Span


@dataclass(frozen=True, slots=True)
class SignalDecl:
    ident: Ident
    unit: str
    doc: str
    span: Span


@dataclass(frozen=True, slots=True)
class ParamDecl:
    ident: Ident
    default: float
    lo: float
    hi: float
    span: Span
    range_span: Span | None = None  # the `[lo, hi]` as written, for diagnostics
    default_span: Span | None = None
    unit: str = ""  # as written after the range; "" when not given


@dataclass(frozen=True, slots=True)
class LetDecl:
    ident: Ident
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Setting:
    """``and = prod`` and friends inside a block. ``value`` is the name, or a number's source
    text when ``number`` is set (``resolution = 1000``); ``args`` are the arguments of a call
    (``activation = threshold(">=", 0.3)``: numbers and strings, each with its span), None
    without parentheses."""

    key: str
    value: Ident
    span: Span
    number: float | None = None
    args: tuple[tuple[float | str, Span], ...] | None = None


@dataclass(frozen=True, slots=True)
class InputDecl:
    ident: Ident
    lo: float
    hi: float
    unit: str
    binding: Expr
    terms: tuple[TermDecl, ...]
    span: Span
    range_span: Span | None = None  # the `[lo, hi]` as written, for diagnostics


@dataclass(frozen=True, slots=True)
class OutTermDecl:
    ident: Ident
    value: Expr
    span: Span
    height: float | None = None  # `height H` as written (membership terms only)
    height_span: Span | None = None


@dataclass(frozen=True, slots=True)
class OutputDecl:
    ident: Ident
    lo: float
    hi: float
    unit: str
    default: float | None
    terms: tuple[OutTermDecl, ...]
    span: Span
    range_span: Span | None = None  # the `[lo, hi]` as written, for diagnostics
    default_span: Span | None = None
    clip: bool = True  # False: `unclipped`


@dataclass(frozen=True, slots=True)
class IsTerm:
    """``input is [not] [HEDGE...] term`` (``negated`` for a leading ``not``); ``hedges`` are
    the other words before the term as written (they may include ``not``)."""

    input: Ident
    term: Ident
    negated: bool
    span: Span
    hedges: tuple[Ident, ...] = ()


@dataclass(frozen=True, slots=True)
class NotA:
    arg: Antecedent
    span: Span


@dataclass(frozen=True, slots=True)
class AndA:
    left: Antecedent
    right: Antecedent
    span: Span


@dataclass(frozen=True, slots=True)
class OrA:
    left: Antecedent
    right: Antecedent
    span: Span


@dataclass(frozen=True, slots=True)
class Always:
    span: Span


@dataclass(frozen=True, slots=True)
class IsIdx:
    """A resolved ``input is [not] [HEDGE...] term``: indices into the block's inputs and that
    input's terms. The degree is ``h1(h2(...hk(mu)))`` for ``hedges = (h1, ..., hk)`` (applied
    right to left, as FuzzyLite does; ``"not"`` may be one of them), then ``1 - that`` when
    ``negated`` (a leading ``not``). Hedges: ``not``, ``very``, ``somewhat``, ``extremely``,
    ``seldom`` (``x is any`` is checked into :class:`Always`)."""

    input: int
    term: int
    negated: bool
    span: Span
    hedges: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Consequent:
    """``out is term`` (``output`` set), a bare ``term``, a number or a parenthesised
    expression (``value`` set)."""

    output: Ident | None
    term: Ident | None
    value: Expr | None
    span: Span
    hedges: tuple[Ident, ...] = ()  # `out is HEDGE... term`


@dataclass(frozen=True, slots=True)
class Rule:
    antecedent: Antecedent
    consequents: tuple[Consequent, ...]
    weight: float
    span: Span
    weight_span: Span | None = None  # the written weight, if any


@dataclass(frozen=True, slots=True)
class FisDecl:
    ident: Ident
    settings: tuple[Setting, ...]
    inputs: tuple[InputDecl, ...]
    outputs: tuple[OutputDecl, ...]
    rules: tuple[Rule, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class MatrixRow:
    ident: Ident
    values: tuple[tuple[float, Span], ...]
    span: Span


@dataclass(frozen=True, slots=True)
class MatrixDecl:
    ident: Ident
    row_scale: Ident
    col_scale: Ident
    lo: float
    hi: float
    settings: tuple[Setting, ...]
    columns: tuple[Ident, ...]
    rows: tuple[MatrixRow, ...]
    span: Span
    range_span: Span | None = None  # the `[lo, hi]` as written, for diagnostics


@dataclass(frozen=True, slots=True)
class FactorDecl:
    ident: Ident
    kind: Literal["performance", "external", "internal"]
    label: str
    settings: tuple[Setting, ...]
    inputs: tuple[InputDecl, ...]
    likelihood: tuple[tuple[Rule, ...], ...]  # one entry per `likelihood { }` block written
    severity_levels: tuple[Ident, ...]
    severity: tuple[tuple[Rule, ...], ...]
    via: tuple[Ident, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class RiskDecl:
    ident: Ident
    factors: tuple[Ident, ...] | None  # None: every factor of the model
    base: float | None  # None: natural logarithm
    span: Span


@dataclass(frozen=True, slots=True)
class ObjectiveDecl:
    ident: Ident
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class RequireDecl:
    """``require NAME: LEFT OP RIGHT``: a hard constraint a plan must satisfy."""

    ident: Ident
    left: Expr
    op: Literal[">=", "<="]
    right: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class Cond:
    """``NAME >= x``, ``NAME <= x`` or ``NAME in [lo, hi]`` in a ``when`` region."""

    ident: Ident
    lo: float
    hi: float
    span: Span


@dataclass(frozen=True, slots=True)
class ExpectDecl:
    """``expect NAME: PROPERTY``; which fields are set depends on ``kind``:

    * ``cmp``: ``left op right`` per sample, over ``region`` (or at the ``point``);
    * ``monotone``: ``left`` non-decreasing (``increasing``) or non-increasing in ``var``;
    * ``covers``: every value of input ``var`` of block ``block`` has a term with degree > 0;
    * ``fires``: every rule of block ``block`` fires somewhere in the region;
    * ``same``: ``left`` equals the same expression in the file ``other``.
    """

    ident: Ident
    kind: Literal["cmp", "monotone", "covers", "fires", "same"]
    left: Expr | None
    op: Literal[">=", "<=", "=="] | None
    right: Expr | None
    var: Ident | None
    increasing: bool
    block: Ident | None
    other: str | None
    point: tuple[tuple[Ident, float], ...]
    tolerance: float | None
    region: tuple[Cond, ...]
    span: Span


Decl = (
    UseDecl | ScaleDecl | SignalDecl | ParamDecl | LetDecl | FisDecl | MatrixDecl | FactorDecl
    | RiskDecl | ObjectiveDecl | RequireDecl | ExpectDecl
)
@dataclass(frozen=True, slots=True)
class IsOut:
    """A resolved ``output is [not] [HEDGE...] term`` in a rule of the output's own block
    (FuzzyLite's chaining): the degree the rules written before this one gave that term, after
    their consequents' hedges, joined by the block's ``aggregation`` (Mamdani) or added
    (Tsukamoto); 0 when none concludes it. Hedges and ``negated`` as in :class:`IsIdx`."""

    output: int
    term: int
    negated: bool
    span: Span
    hedges: tuple[str, ...] = ()


Antecedent = IsTerm | IsIdx | IsOut | NotA | AndA | OrA | Always


@dataclass(frozen=True, slots=True)
class Module:
    """One parsed file."""

    file: str
    decls: tuple[Decl, ...]


# --------------------------------------------------------------------------- checked model


@dataclass(frozen=True, slots=True)
class FisInput:
    """A crisp block input: ``key = clip(binding, lo, hi)`` and its terms."""

    key: str
    lo: float
    hi: float
    binding: Expr
    terms: tuple[TermDecl, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class FisOutput:
    """A block output; ``default`` is its value when no rule fires (may be NaN).

    ``terms`` are the output's membership terms (Mamdani and Tsukamoto blocks; empty in a
    Takagi-Sugeno block, whose consequents are expressions). ``clip``: whether the value is
    clipped to ``[lo, hi]`` (``unclipped`` turns it off; a Mamdani output's grid still spans
    the range).
    """

    key: str
    lo: float
    hi: float
    default: float
    span: Span
    terms: tuple[TermDecl, ...] = ()
    clip: bool = True


@dataclass(frozen=True, slots=True)
class FisRule:
    """A resolved rule: its antecedent uses :class:`IsIdx` (and :class:`IsOut`); ``consequents`` are (output index,
    value) pairs whose values read only the block's inputs and params (Takagi-Sugeno);
    ``fuzzy`` are (output index, term index, hedges) triples (Mamdani and Tsukamoto: the
    output's membership term, its degree modified by the hedges, right to left). ``hedges``,
    when not empty, holds each Takagi-Sugeno consequent's hedges, which modify the degree that
    consequent is weighted with."""

    antecedent: Antecedent
    consequents: tuple[tuple[int, Expr], ...]
    weight: float
    span: Span
    fuzzy: tuple[tuple[int, int, tuple[str, ...]], ...] = ()
    hedges: tuple[tuple[str, ...], ...] = ()  # per Takagi-Sugeno consequent (FuzzyLite's `y is very t`); () if none


#: t-norms (``and``, ``implication``): min, prod, bounded (max(0, a+b-1)), drastic, einstein,
#: hamacher, nilpotent (FuzzyLite's Minimum ... NilpotentMinimum).
TNORMS = ("min", "prod", "bounded", "drastic", "einstein", "hamacher", "nilpotent")
#: s-norms (``or``, ``aggregation``): max, probor, bounded (min(1, a+b)), drastic, einstein,
#: hamacher, nilpotent, normalized, sum (FuzzyLite's Maximum ... UnboundedSum).
SNORMS = ("max", "probor", "bounded", "drastic", "einstein", "hamacher", "nilpotent", "normalized", "sum")
#: Defuzzifiers: weighted average / sum (Takagi-Sugeno, and Tsukamoto when the outputs have
#: membership terms) and the integral ones (Mamdani) over ``resolution`` midpoints of the range.
DEFUZZIFIERS = ("wtaver", "wtsum", "centroid", "bisector", "mom", "som", "lom")
MAMDANI = ("centroid", "bisector", "mom", "som", "lom")


@dataclass(frozen=True, slots=True)
class Activation:
    """Which rules take part, FuzzyLite's activation methods: ``general`` (all), ``first``/
    ``last`` (the first/last ``count`` rules, in rule order, whose degree is > 0 and >=
    ``threshold``), ``highest``/``lowest`` (the ``count`` rules of highest/lowest degree > 0,
    ties to the earlier rule), ``proportional`` (degrees > 0 divided by their sum),
    ``threshold`` (rules whose degree ``op`` ``threshold`` holds, ``op`` one of < <= == != >= >).
    Degrees include the rule weight."""

    kind: Literal["general", "first", "last", "highest", "lowest", "proportional", "threshold"] = "general"
    count: int = 1
    threshold: float = 0.0
    op: str = ">"


@dataclass(frozen=True, slots=True)
class FisStep:
    """A block: the lowered form of `fis`, `factor` and `matrix`.

    Takagi-Sugeno when ``defuzz`` is ``wtaver``/``wtsum`` and the outputs have no terms;
    Tsukamoto when they do (each rule's value is its term's inverse at the rule's degree);
    Mamdani when ``defuzz`` is one of :data:`MAMDANI` (each rule's term is cut by
    ``implication`` at its degree, the cuts joined by ``aggregation``, the result defuzzified
    over ``resolution`` midpoints of the output's range).
    """

    name: str
    inputs: tuple[FisInput, ...]
    outputs: tuple[FisOutput, ...]
    rules: tuple[FisRule, ...]
    and_op: str  # one of TNORMS
    or_op: str  # one of SNORMS
    defuzz: str  # one of DEFUZZIFIERS
    span: Span
    implication: str = "min"  # one of TNORMS
    aggregation: str = "max"  # one of SNORMS
    resolution: int = 1000
    activation: Activation = Activation()


@dataclass(frozen=True, slots=True)
class LetStep:
    key: str
    expr: Expr
    span: Span


@dataclass(frozen=True, slots=True)
class RiskStep:
    """Λ = log_base(sum of exp(level)) over ``levels`` (keys of factor levels)."""

    key: str
    levels: tuple[str, ...]
    base: float | None
    span: Span


Step = FisStep | LetStep | RiskStep


@dataclass(frozen=True, slots=True)
class Constraint:
    """A checked ``require``, reduced over time to two per-trajectory expressions.

    ``margin`` is >= 0 exactly when the constraint holds and is the signed depth otherwise
    (``LEFT - RIGHT`` for ``>=``, ``RIGHT - LEFT`` for ``<=``); a constraint written on
    per-sample values must hold at every sample, so its margin is the time minimum of the
    per-sample one. ``violation`` is ``max(0, -margin)``: 0 when it holds, growing with the
    depth of the violation (a penetration depth counts in full: nothing is clamped). Both read
    per-sample values only inside time aggregates, like an objective.

    Attributes:
        name: The constraint's name (unique among the model's names).
        op: The comparison as written.
        per_sample: Whether it was written on per-sample values (no time aggregate).
        margin: Signed margin, per trajectory.
        violation: Violation magnitude, per trajectory.
        signals: Signals the constraint reads, in first-use order.
        unit: Unit of the compared quantity, when the checker could infer it.
        span: The whole statement.
    """

    name: str
    op: Literal[">=", "<="]
    per_sample: bool
    margin: Expr
    violation: Expr
    signals: tuple[str, ...]
    unit: str | None
    span: Span


@dataclass(frozen=True, slots=True)
class Expectation:
    """A checked ``expect``: names resolved, the search box fixed.

    Attributes:
        name: The property's name.
        kind: As in :class:`ExpectDecl`.
        left: The per-sample value the property is about (``cmp``, ``monotone``, ``same``).
        op: The comparison of ``cmp``.
        right: Its other side (``cmp``).
        var: The signal or param of ``monotone``; the input key of ``covers``.
        increasing: Direction of ``monotone``.
        block: The block of ``covers`` and ``fires``.
        other: The other file of ``same``, resolved.
        point: The example's values (``cmp`` with ``at``): name -> value.
        tolerance: Allowed difference of ``==`` and of monotone steps.
        box: Search range of every signal and param: name -> (lo, hi); the region applied.
        breakpoints: Values every search draws first, per name: term breakpoints and range ends.
        span: The whole statement.
    """

    name: str
    kind: Literal["cmp", "monotone", "covers", "fires", "same"]
    left: Expr | None
    op: Literal[">=", "<=", "=="] | None
    right: Expr | None
    var: str | None
    increasing: bool
    block: str | None
    other: str | None
    point: tuple[tuple[str, float], ...]
    tolerance: float
    box: tuple[tuple[str, float, float], ...]
    breakpoints: tuple[tuple[str, tuple[float, ...]], ...]
    span: Span


@dataclass(frozen=True, slots=True)
class FactorInfo:
    name: str
    kind: Literal["performance", "external", "internal"]
    label: str
    severity_levels: tuple[str, ...]
    span: Span


@dataclass(frozen=True, slots=True)
class Model:
    """A checked model: what every backend compiles.

    Attributes:
        file: The root file.
        signals: Signals the model reads (declared or implied), in first-use order.
        params: Parameters with defaults and ranges.
        steps: Computations in dependency order.
        outputs: Keys exposed to users (``FACTOR.level``, ``FIS.OUT``, the risk, ...).
        factors: The factors, in declaration order.
        risk: Key of the global risk Λ, if declared.
        objective: The objective's name and expression over per-sample keys, if declared.
        units: Unit of each signal and output key that has one.
        declared_signals: Every signal declared by the files, read or not.
        constraints: The ``require`` statements, in declaration order.
        expectations: The ``expect`` statements, in declaration order.
    """

    file: str
    signals: tuple[str, ...]
    params: tuple[ParamDecl, ...]
    steps: tuple[Step, ...]
    outputs: tuple[str, ...]
    factors: tuple[FactorInfo, ...]
    risk: str | None
    objective: ObjectiveDecl | None
    units: tuple[tuple[str, str], ...]
    declared_signals: tuple[str, ...] = ()
    constraints: tuple[Constraint, ...] = ()
    expectations: tuple[Expectation, ...] = ()


def expr_vars(e: Expr) -> Iterator[Var]:
    """Every resolved reference of ``e``, in source order."""
    if isinstance(e, Var):
        yield e
    elif isinstance(e, Neg):
        yield from expr_vars(e.arg)
    elif isinstance(e, BinOp):
        yield from expr_vars(e.left)
        yield from expr_vars(e.right)
    elif isinstance(e, Call):
        for a in e.args:
            yield from expr_vars(a)


def propositions(a: Antecedent) -> Iterator[IsIdx | IsOut]:
    """The propositions (``x is t``, ``output is t``) of a resolved condition, left to right."""
    if isinstance(a, IsIdx | IsOut):
        yield a
    elif isinstance(a, NotA):
        yield from propositions(a.arg)
    elif isinstance(a, AndA | OrA):
        yield from propositions(a.left)
        yield from propositions(a.right)


def chained_terms(step: FisStep) -> set[tuple[int, int]]:
    """The (output, term) pairs the conditions of ``step``'s rules read (:class:`IsOut`)."""
    return {(p.output, p.term) for r in step.rules for p in propositions(r.antecedent) if isinstance(p, IsOut)}


def used_terms(step: FisStep) -> list[tuple[int, int]]:
    """The (input, term) pairs the rules of ``step`` read, sorted: what a backend must evaluate."""
    return sorted({(p.input, p.term) for r in step.rules for p in propositions(r.antecedent) if isinstance(p, IsIdx)})
