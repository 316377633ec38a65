"""Why a model gives the values it gives at one point: ``riskdsl eval --explain`` and
``model.explain(...)``; and the inputs outside their ranges, which the evaluator clamps.

For every block (a factor, its risk matrix, a ``fis``), in evaluation order:

* each input: the value of its binding, the value after clamping to the input's range, and the
  membership degree of each of its terms;
* the rules that fired (strength > 0): where they are, their antecedent, how strongly they fired
  (the antecedent's degree times the rule's weight) and what they conclude;
* the outputs (likelihood and severity of a factor, the level its matrix gives, a fis's outputs).

Then the global risk Λ and the levels it combines. The values are the numpy evaluator's own
(:meth:`Evaluator.environment`), so an explanation never disagrees with ``riskdsl eval``.

:func:`out_of_range` counts the binding values outside their input's range in any batch; the
CLI reports them on stderr (``riskdsl eval``, ``--strict`` makes them an error).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from riskdsl.lang import ir, membership
from riskdsl.lang.errors import EvalError, Span

if TYPE_CHECKING:
    from riskdsl import RiskModel

__all__ = ["BlockExplanation", "Explanation", "InputReading", "OutOfRange", "RuleFiring", "explain",
           "out_of_range"]

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class InputReading:
    """One block input at the point.

    Attributes:
        name: The input's name in its block (``d``; a matrix's inputs are its scales' names).
        key: Its key in the model (``collision.d``).
        binding: The expression it is bound to, as the checker resolved it.
        value: The binding's value [the input's unit].
        clamped: The value after clamping to [lo, hi]: what the terms read [the input's unit].
        lo: Lower end of the input's range [the input's unit].
        hi: Upper end of the input's range [the input's unit].
        unit: The unit, "" when the model gives none.
        terms: Membership degree of each term at ``clamped``, in declaration order [1].
    """

    name: str
    key: str
    binding: str
    value: float
    clamped: float
    lo: float
    hi: float
    unit: str
    terms: tuple[tuple[str, float], ...]

    @property
    def out_of_range(self) -> bool:
        """Whether the binding's value lies outside [lo, hi] (NaN is not: it propagates)."""
        return self.value < self.lo or self.value > self.hi


@dataclass(frozen=True, slots=True)
class RuleFiring:
    """A rule that fired.

    Attributes:
        span: Where it is written (for a matrix, the cell).
        text: Its antecedent and conclusions, as written or (for matrix cells) as read.
        degree: The antecedent's degree [1].
        weight: The rule's weight [1].
        conclusions: (output key, value the rule gives it) [the output's unit].
    """

    span: Span
    text: str
    degree: float
    weight: float
    conclusions: tuple[tuple[str, float], ...]

    @property
    def strength(self) -> float:
        """degree * weight: the rule's share in the weighted average [1]."""
        return self.degree * self.weight


@dataclass(frozen=True, slots=True)
class BlockExplanation:
    """One block at the point.

    Attributes:
        name: The block's name (``collision``; a factor's matrix is ``collision.level``).
        kind: ``factor``, ``matrix`` or ``fis``.
        factor: For a factor's matrix, the factor's name; else "".
        label: A factor's label; else "".
        span: Where the block is declared.
        inputs: Its inputs.
        fired: The rules with a non-zero strength, strongest first.
        rules: How many rules the block has.
        outputs: (output key, value), in declaration order.
        defuzz: ``wtaver`` (weighted average of the conclusions) or ``wtsum`` (weighted sum).
    """

    name: str
    kind: Literal["factor", "matrix", "fis"]
    factor: str
    label: str
    span: Span
    inputs: tuple[InputReading, ...]
    fired: tuple[RuleFiring, ...]
    rules: int
    outputs: tuple[tuple[str, float], ...]
    defuzz: str


@dataclass(frozen=True, slots=True)
class OutOfRange:
    """Binding values outside an input's range, over a batch.

    Attributes:
        block: The block's name.
        input: The input's name in its block.
        span: Where the input's binding is written (for a factor's or fis's input, in its
            declaration; for a matrix's, the scale named in its header), else the declaration.
        lo: Lower end of the range [the input's unit].
        hi: Upper end of the range [the input's unit].
        count: How many values lie outside.
        total: How many values were evaluated.
        low: The smallest value outside, or None when none is below lo.
        high: The largest value outside, or None when none is above hi.
    """

    block: str
    input: str
    span: Span
    lo: float
    hi: float
    count: int
    total: int
    low: float | None
    high: float | None

    def merged(self, other: OutOfRange) -> OutOfRange:
        """This count and ``other``'s (the same input over another chunk) together."""
        def pick(a: float | None, b: float | None, f: Any) -> float | None:
            return b if a is None else a if b is None else f(a, b)

        return OutOfRange(self.block, self.input, self.span, self.lo, self.hi, self.count + other.count,
                          self.total + other.total, pick(self.low, other.low, min), pick(self.high, other.high, max))

    def message(self, what: str = "value", *, clamped: bool = True) -> str:
        """What a user is told, e.g. ``input 'd' of 'collision': 3 of 10 rows outside its range
        [0, 1.5] (up to 10): clamped``; for a single value, the value. The input's location is
        ``span``, for a diagnostic.

        Args:
            what: The noun that counts the values (``row``, ``value``).
            clamped: Say that the values were clamped (they were not when this is an error).
        """
        where = f"input '{self.input}' of '{self.block}'"
        bounds = f"[{_g(self.lo)}, {_g(self.hi)}]"
        if self.total == 1:
            value = self.low if self.low is not None else self.high
            to = self.lo if self.low is not None else self.hi
            return f"{where} is {_g(value or 0.0)}, outside its range {bounds}" + f": clamped to {_g(to)}" * clamped
        seen = ([] if self.low is None else [f"down to {_g(self.low)}"]) + \
            ([] if self.high is None else [f"up to {_g(self.high)}"])
        return (f"{where}: {self.count} of {self.total} {what}{'s' * (self.total != 1)} outside its range {bounds} "
                f"({', '.join(seen)})" + ": clamped" * clamped)


@dataclass(frozen=True, slots=True)
class Explanation:
    """A model at one point, block by block (see the module's doc).

    Attributes:
        file: The model's root file.
        signals: The signal values given (the ones the model reads) [their units].
        params: Every param's value, defaults included [their units].
        blocks: The blocks in evaluation order.
        risk: (key, value, the levels it combines as (key, value)), or None without a risk.
        risk_base: The base of the risk's logarithm, None for the natural logarithm.
        outputs: Every output of the model, as ``riskdsl eval`` prints them.
    """

    file: str
    signals: tuple[tuple[str, float], ...]
    params: tuple[tuple[str, float], ...]
    blocks: tuple[BlockExplanation, ...]
    risk: tuple[str, float, tuple[tuple[str, float], ...]] | None
    outputs: tuple[tuple[str, float], ...]
    risk_base: float | None = None

    @property
    def out_of_range(self) -> tuple[InputReading, ...]:
        """The inputs whose binding's value was clamped."""
        return tuple(i for b in self.blocks for i in b.inputs if i.out_of_range)

    def as_json(self) -> dict[str, Any]:
        """The explanation as plain JSON values (NaN and infinities as null)."""
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        def block(b: BlockExplanation) -> dict[str, Any]:
            return {
                "name": b.name, "kind": b.kind, "factor": b.factor or None, "label": b.label or None,
                "at": str(b.span), "defuzz": b.defuzz, "rules": b.rules,
                "inputs": [{"name": i.name, "key": i.key, "binding": i.binding, "value": num(i.value),
                            "clamped": num(i.clamped), "range": [i.lo, i.hi], "unit": i.unit or None,
                            "out_of_range": i.out_of_range, "terms": {t: num(d) for t, d in i.terms}}
                           for i in b.inputs],
                "fired": [{"at": str(r.span), "rule": r.text, "degree": num(r.degree), "weight": r.weight,
                           "strength": num(r.strength), "conclusions": {k: num(v) for k, v in r.conclusions}}
                          for r in b.fired],
                "outputs": {k: num(v) for k, v in b.outputs},
            }

        risk = None
        if self.risk is not None:
            key, value, levels = self.risk
            risk = {"key": key, "value": num(value), "base": self.risk_base,
                    "levels": {k: num(v) for k, v in levels}}
        return {
            "file": self.file,
            "signals": {k: num(v) for k, v in self.signals},
            "params": {k: num(v) for k, v in self.params},
            "blocks": [block(b) for b in self.blocks],
            "risk": risk,
            "outputs": {k: num(v) for k, v in self.outputs},
            "out_of_range": [i.key for i in self.out_of_range],
        }

    def text(self) -> str:
        """The explanation as readable text, one block after another."""
        lines: list[str] = []
        if self.signals:
            lines.append("signals: " + ", ".join(f"{k} = {_g(v)}" for k, v in self.signals))
        if self.params:
            lines.append("params: " + ", ".join(f"{k} = {_g(v)}" for k, v in self.params))
        for b in self.blocks:
            lines.append("")
            lines += _block_text(b)
        if self.risk is not None:
            key, value, levels = self.risk
            lines.append("")
            top = sorted(levels, key=lambda kv: -kv[1] if math.isfinite(kv[1]) else -math.inf)
            log = "log-sum-exp" if self.risk_base is None else f"base-{_g(self.risk_base)} log-sum-exp"
            lines.append(f"{key} = {_g(value)}: {log} of {len(levels)} level{'s' * (len(levels) != 1)}, "
                         f"highest first: " + ", ".join(f"{k} {_g(v)}" for k, v in top))
        return "\n".join(lines) + "\n"


def _block_text(b: BlockExplanation) -> list[str]:
    if b.kind == "factor":
        head = f"factor {b.name}" + (f' "{b.label}"' if b.label else "")
    elif b.kind == "matrix":
        head = f"matrix {b.name}" + (f" (the level of factor {b.factor})" if b.factor else "")
    else:
        head = f"fis {b.name}"
    out = [f"{head}  [{b.span}]"]
    for i in b.inputs:
        unit = f" {i.unit}" if i.unit and i.unit != "1" else ""
        value = _g(i.value) + unit
        if i.out_of_range:
            value += f", outside [{_g(i.lo)}, {_g(i.hi)}]: clamped to {_g(i.clamped)}"
        degrees = ", ".join(f"{t} {_g(d)}" for t, d in i.terms if d != 0.0) or "no term"
        binding = "" if i.binding == i.name else f" = {i.binding}"
        out.append(f"  input {i.name}{binding} = {value}; {degrees}")
    how = {"wtaver": "weighted average", "wtsum": "weighted sum"}.get(b.defuzz, f"{b.defuzz} of the cuts")
    out.append(f"  {len(b.fired)} of {b.rules} rule{'s' * (b.rules != 1)} fired")
    width = max((len(r.text) for r in b.fired), default=0)
    for key, out_value in b.outputs:
        # Grouped by the output each rule concludes: a factor's likelihood rules, then its
        # severity rules; a rule that concludes two outputs is listed under both.
        mine = [(r, v) for r in b.fired for k, v in r.conclusions if k == key]
        total = sum(r.strength for r, _ in mine)
        if mine:
            out.append(f"  {key} = {_g(out_value)}: {how} of {len(mine)} rule{'s' * (len(mine) != 1)}"
                       + (f" (total strength {_g(total)})" if b.defuzz == "wtaver" else ""))
        else:
            out.append(f"  {key} = {_g(out_value)}: no rule fired, its default")
        for r, v in mine:
            weight = f" (weight {_g(r.weight)})" if r.weight != 1.0 else ""
            value = "" if math.isnan(v) else f"  => {_g(v)}"  # a Mamdani/Tsukamoto rule's text names its term
            out.append(f"    {r.strength:>8.4g}  {r.text:<{width}}{value}{weight}  [{r.span}]")
    return out


def _short(key: str, block: str) -> str:
    return key[len(block) + 1:] if key.startswith(block + ".") else key


def _g(x: float) -> str:
    return f"{x:.6g}"


# --------------------------------------------------------------------------- building


def _expr_text(e: ir.Expr) -> str:
    """An expression as the checker resolved it (names are model keys)."""
    if isinstance(e, ir.Num):
        return _g(e.value)
    if isinstance(e, ir.Var):
        return e.key
    if isinstance(e, ir.Neg):
        return f"-{_expr_text(e.arg)}"
    if isinstance(e, ir.BinOp):
        return f"({_expr_text(e.left)} {e.op} {_expr_text(e.right)})"
    if isinstance(e, ir.Call):
        fn = e.fn.removeprefix("time_")
        return f"{fn}({', '.join(_expr_text(a) for a in e.args)})"
    return "?"  # pragma: no cover (the checker resolves every name)


def _antecedent_text(a: ir.Antecedent, step: ir.FisStep, names: list[str], top: bool = True) -> str:
    if isinstance(a, ir.IsIdx | ir.IsOut):
        if isinstance(a, ir.IsIdx):
            name, terms = names[a.input], step.inputs[a.input].terms
        else:
            out = step.outputs[a.output]
            name, terms = _short(out.key, step.name), out.terms
        hedges = "".join(f"{h} " for h in a.hedges)
        return f"{name} is {'not ' if a.negated else ''}{hedges}{terms[a.term].ident.name}"
    if isinstance(a, ir.Always):
        return "always"
    if isinstance(a, ir.NotA):
        return f"not {_antecedent_text(a.arg, step, names, False)}"
    if isinstance(a, ir.AndA | ir.OrA):
        op = "and" if isinstance(a, ir.AndA) else "or"
        text = f"{_antecedent_text(a.left, step, names, False)} {op} {_antecedent_text(a.right, step, names, False)}"
        return text if top or isinstance(a, ir.AndA) else f"({text})"
    return "?"  # pragma: no cover


def _input_name(step: ir.FisStep, i: ir.FisInput) -> str:
    # Factor and fis inputs are BLOCK.INPUT; a matrix's are MATRIX:SCALE.
    for sep in (":", "."):
        if i.key.startswith(step.name + sep):
            return i.key[len(step.name) + 1:]
    return i.key


def _scalar(name: str, value: ArrayLike) -> float:
    arr = np.asarray(value, dtype=float)
    if arr.size != 1:
        raise EvalError(f"explain takes one point: '{name}' has shape {arr.shape}")
    return float(arr.reshape(()))


def explain(model: RiskModel, signals: Mapping[str, ArrayLike], params: Mapping[str, ArrayLike] | None = None
            ) -> Explanation:
    """Explain ``model`` at one point.

    Args:
        model: The checked model.
        signals: One value per signal the model reads [the signal's unit]; extra names are ignored.
        params: Param overrides [the param's unit]; others take their defaults.

    Returns:
        The explanation; ``.text()`` and ``.as_json()`` render it.

    Raises:
        EvalError: A signal is missing or not a single number, or a param is unknown, out of
            range or not a single number.
    """
    point = {k: _scalar(k, v) for k, v in signals.items() if k in model.signals}
    overrides = {k: _scalar(k, v) for k, v in (params or {}).items()}
    env = model.evaluator.environment({**point, **{k: v for k, v in signals.items() if k not in point}}, overrides)
    values = {k: float(np.asarray(v).reshape(-1)[0]) for k, v in env.items()}
    m = model.ir
    units = dict(m.units)
    factors = {f.name: f for f in m.factors}
    level_of = {f"{f}.level": f for f in factors}
    blocks: list[BlockExplanation] = []
    risk, base = None, None
    for step in m.steps:
        if isinstance(step, ir.RiskStep):
            risk = (step.key, values[step.key], tuple((k, values[k]) for k in step.levels))
            base = step.base
            continue
        if not isinstance(step, ir.FisStep):
            continue
        blocks.append(_explain_step(step, env, values, units, factors, level_of))
    outputs = tuple((k, values[k]) for k in m.outputs)
    return Explanation(m.file, tuple((k, point[k]) for k in m.signals if k in point),
                       tuple((p.ident.name, values[p.ident.name]) for p in m.params), tuple(blocks), risk, outputs,
                       base)


def _explain_step(step: ir.FisStep, env: Mapping[str, Array], values: Mapping[str, float], units: Mapping[str, str],
                  factors: Mapping[str, ir.FactorInfo], level_of: Mapping[str, str]) -> BlockExplanation:
    names = [_input_name(step, i) for i in step.inputs]
    inputs = []
    for name, i in zip(names, step.inputs):
        raw = float(np.asarray(env[f"{i.key}@raw"]).reshape(-1)[0])
        x = values[i.key]
        terms = tuple((t.ident.name, float(membership.evaluate(t.mf.kind, t.mf.params, np.asarray(x), t.mf.height)))
                      for t in i.terms)
        inputs.append(InputReading(name, i.key, _expr_text(i.binding), raw, x, i.lo, i.hi, units.get(i.key, ""), terms))
    fired = []
    for n, r in enumerate(step.rules, 1):
        degree = float(np.asarray(env[f"{step.name}#{n}"]).reshape(-1)[0])
        # Under an activation method, a rule fires when it takes part with a degree above 0.
        active = env.get(f"{step.name}#{n}:active")
        if not (degree if active is None else float(np.asarray(active).reshape(-1)[0])) > 0.0:
            continue
        conclusions = tuple((step.outputs[k].key, float(np.asarray(env[f"{step.name}#{n}.{step.outputs[k].key}"])
                                                        .reshape(-1)[0])) for k, _ in r.consequents)
        # A Mamdani or Tsukamoto rule concludes a term, not a value: NaN here, the term in the text.
        conclusions += tuple((step.outputs[k].key, math.nan) for k, _, _ in r.fuzzy)
        text = _antecedent_text(r.antecedent, step, names)
        if r.fuzzy:
            text += " => " + ", ".join(f"{_short(step.outputs[k].key, step.name)} is {''.join(h + ' ' for h in hs)}"
                                       f"{step.outputs[k].terms[j].ident.name}" for k, j, hs in r.fuzzy)
        fired.append(RuleFiring(r.span, text, degree, r.weight, conclusions))
    fired.sort(key=lambda f: -f.strength)
    kind: Literal["factor", "matrix", "fis"]
    factor = ""
    if step.name in factors:
        kind = "factor"
    elif step.name in level_of or any(":" in i.key for i in step.inputs):
        kind, factor = "matrix", level_of.get(step.name, "")
    else:
        kind = "fis"
    label = factors[step.name].label if kind == "factor" else ""
    return BlockExplanation(step.name, kind, factor, label, step.span, tuple(inputs), tuple(fired), len(step.rules),
                            tuple((o.key, values[o.key]) for o in step.outputs), step.defuzz)


def _where(i: ir.FisInput) -> Span:
    span = getattr(i.binding, "span", None)
    # A one-line binding is where the value comes in; a factor's matrix binds its whole block.
    return span if isinstance(span, Span) and span.line == span.end_line else i.span


def out_of_range(model: RiskModel, env: Mapping[str, ArrayLike]) -> list[OutOfRange]:
    """The inputs whose binding has values outside the input's range in ``env``.

    Args:
        model: The checked model.
        env: Every value of the model over a batch (:meth:`Evaluator.environment`).

    Returns:
        One entry per input with at least one value outside its range (NaN values are not
        counted: they propagate instead of being clamped), in evaluation order.
    """
    found = []
    arrays = {k: np.asarray(v, dtype=float) for k, v in env.items()}
    shape = np.broadcast_shapes(*(a.shape for a in arrays.values())) if arrays else ()
    total = int(np.prod(shape, dtype=np.int64))
    with np.errstate(all="ignore"):
        for step in model.ir.steps:
            if not isinstance(step, ir.FisStep):
                continue
            for i in step.inputs:
                raw = np.broadcast_to(arrays[f"{i.key}@raw"], shape)
                below, above = raw < i.lo, raw > i.hi
                count = int(np.count_nonzero(below) + np.count_nonzero(above))
                if count:
                    found.append(OutOfRange(step.name, _input_name(step, i), _where(i), i.lo, i.hi, count, total,
                                            float(raw[below].min()) if below.any() else None,
                                            float(raw[above].max()) if above.any() else None))
    return found
