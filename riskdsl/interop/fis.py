"""MATLAB Fuzzy Logic Toolbox ``.fis`` <-> riskdsl, for Sugeno and Mamdani systems.

``import_fis(path)`` reads a ``Type='sugeno'`` or ``Type='mamdani'`` system and gives `.risk`
text; ``export_fis(model, block)`` writes one block of a checked model as a ``.fis`` file.
MATLAB's conventions: ``gaussmf [sigma c]``, ``gauss2mf [sigma1 c1 sigma2 c2]``, ``gbellmf [a b
c]`` (width, slope, centre), ``sigmf [a c]``, ``dsigmf``/``psigmf [a1 c1 a2 c2]``, ``smf``,
``zmf``, ``pimf``, ``trimf``, ``trapmf``, ``linsmf``/``linzmf``, and FuzzyLite's extensions
(``rampmf``, ``rectmf``, ``cosinemf``, ``concavemf``, ``spikemf``, ``binarymf``, ``discretemf``,
in FuzzyLite's parameter order); Sugeno outputs ``'constant',[c]`` and ``'linear',[c1 ... cn
c0]``; a rule ``i1 i2, o1 (w) : 1|2`` names a term of each input (0: none, negative: NOT, a
fraction: FuzzyLite's hedge codes), joined by AND (1) or OR (2). MATLAB never clips an output to
its range and gives the middle of the range where no rule fires; the importer keeps both
(docs/interop.md).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from riskdsl.interop.fll import _map_term
from riskdsl.interop.tsk import (
    MAMDANI, Block, Engine, Input, Issues, OutTerm, Output, Rule, Term, Translation, Undual, block_engine, chained,
    finish_import, fmt, make_blocks, name_scopes, nnf, read_source, settle_outputs, undual_message,
)
from riskdsl.lang import ir
from riskdsl.lang.errors import Span

__all__ = ["export_fis", "import_fis", "import_fis_text", "read_fis", "write_fis"]

TOOL = "MATLAB"

# MATLAB's membership functions: (FuzzyLite's class, number of parameters, MATLAB -> FuzzyLite order).
_MF: dict[str, tuple[str, int, tuple[int, ...]]] = {
    "trimf": ("Triangle", 3, (0, 1, 2)), "trapmf": ("Trapezoid", 4, (0, 1, 2, 3)),
    "gaussmf": ("Gaussian", 2, (1, 0)), "gauss2mf": ("GaussianProduct", 4, (1, 0, 3, 2)),
    "gbellmf": ("Bell", 3, (2, 0, 1)), "sigmf": ("Sigmoid", 2, (1, 0)),
    "dsigmf": ("SigmoidDifference", 4, (1, 0, 2, 3)), "psigmf": ("SigmoidProduct", 4, (1, 0, 2, 3)),
    "smf": ("SShape", 2, (0, 1)), "zmf": ("ZShape", 2, (0, 1)), "pimf": ("PiShape", 4, (0, 1, 2, 3)),
    "linsmf": ("Ramp", 2, (0, 1)), "linzmf": ("Ramp", 2, (1, 0)),
    # FuzzyLite's own, in its parameter order (its FisExporter writes them so)
    "rampmf": ("Ramp", 2, (0, 1)), "rectmf": ("Rectangle", 2, (0, 1)), "cosinemf": ("Cosine", 2, (0, 1)),
    "concavemf": ("Concave", 2, (0, 1)), "spikemf": ("Spike", 2, (0, 1)), "binarymf": ("Binary", 2, (0, 1)),
}
_AND = {"min": "min", "prod": "prod", "bounded_difference": "bounded", "drastic_product": "drastic",
        "einstein_product": "einstein", "hamacher_product": "hamacher", "nilpotent_minimum": "nilpotent"}
_OR = {"max": "max", "probor": "probor", "bounded_sum": "bounded", "drastic_sum": "drastic",
       "einstein_sum": "einstein", "hamacher_sum": "hamacher", "nilpotent_maximum": "nilpotent",
       "normalized_sum": "normalized", "sum": "sum"}
_DEFUZZ = ("wtaver", "wtsum")
_MAMDANI_DEFUZZ = ("centroid", "bisector", "mom", "som", "lom")
# FuzzyLite writes its hedges into .fis rule codes as fractional parts (MATLAB has none).
_HEDGE_CODES: dict[float, tuple[str, ...]] = {0.05: ("somewhat",), 0.2: ("very",), 0.3: ("extremely",),
                                              0.4: ("very", "very"), 0.01: ("seldom",), 0.99: ("any",)}
_CODE_OF = {v: k for k, v in _HEDGE_CODES.items()}


@dataclass
class _Item:
    key: str
    value: str
    span: Span  # of the value
    line: int
    col: int


@dataclass
class _Section:
    name: str
    span: Span
    items: list[_Item] = field(default_factory=list)
    raw: list[tuple[str, int, int]] = field(default_factory=list)  # [Rules]: text, line, column

    def get(self, key: str) -> _Item | None:
        found = [i for i in self.items if i.key == key]
        return found[-1] if found else None


def _unquote(value: str) -> str:
    value = value.strip()
    if len(value) >= 2 and value[0] == value[-1] == "'":
        return value[1:-1].replace("''", "'")
    return value


def _sections(text: str, file: str, issues: Issues) -> list[_Section]:
    out: list[_Section] = []
    for n, raw in enumerate(text.split("\n"), 1):
        line = raw.rstrip("\r")
        stripped = line.strip()
        if not stripped or stripped[0] in "%#":
            continue
        col = len(line) - len(line.lstrip()) + 1
        if stripped.startswith("[") and stripped.endswith("]"):
            out.append(_Section(stripped[1:-1].strip(), Span(file, n, col, n, col + len(stripped))))
            continue
        if not out:
            issues.error(Span(file, n, col, n, col + len(stripped)), "a line before the first [Section]")
            continue
        if out[-1].name == "Rules":
            out[-1].raw.append((stripped, n, col))
            continue
        key, sep, value = stripped.partition("=")
        if not sep:
            issues.error(Span(file, n, col, n, col + len(stripped)), f"expected 'Key=Value', found '{stripped}'")
            continue
        vcol = col + len(key) + 1 + (len(value) - len(value.lstrip()))
        value = value.strip()
        out[-1].items.append(_Item(key.strip(), value, Span(file, n, vcol, n, vcol + max(len(value), 1)), n, vcol))
    return out


def _numbers(text: str, span: Span, issues: Issues, what: str) -> list[float] | None:
    body = text.strip()
    if body.startswith("[") and body.endswith("]"):
        body = body[1:-1]
    try:
        return [float(x) for x in re.split(r"[\s,;]+", body.strip()) if x]
    except ValueError:
        issues.error(span, f"{what}: expected numbers, got '{text}'")
        return None


def _int(item: _Item | None, issues: Issues) -> int | None:
    if item is None:
        return None
    try:
        return int(float(item.value))
    except ValueError:
        issues.error(item.span, f"{item.key}: expected a whole number, got '{item.value}'")
        return None


_MF_RE = re.compile(r"\s*'((?:[^']|'')*)'\s*:\s*'([^']*)'\s*,\s*(\[[^\]]*\])")


def _mf(item: _Item, issues: Issues) -> tuple[str, str, list[float], Span] | None:
    m = _MF_RE.match(item.value)
    if not m:
        issues.error(item.span, f"{item.key}: expected 'NAME':'TYPE',[PARAMETERS], got {item.value}")
        return None
    name, kind = m.group(1).replace("''", "'"), m.group(2)
    params = _numbers(m.group(3), item.span, issues, item.key)
    if params is None:
        return None
    if not all(math.isfinite(p) for p in params):
        issues.error(item.span, f"{item.key} ('{name}') has a parameter that is not a finite number")
        return None
    kspan = Span(item.span.file, item.line, item.col + m.start(2) - 1, item.line, item.col + m.end(2) + 1)
    return name, kind, params, kspan




def _membership(item: _Item, issues: Issues) -> Term | None:
    parsed = _mf(item, issues)
    if parsed is None:
        return None
    name, kind, p, kspan = parsed
    span = Span(item.span.file, item.line, item.col, item.line, item.col + len(name) + 2)
    if kind in ("constant", "linear"):
        issues.error(kspan, f"'{kind}' is a Sugeno output function, not a membership function")
        return None
    if kind == "discretemf":
        fl_kind, q = "Discrete", list(p)
        if len(q) % 2:
            issues.error(item.span, f"discretemf ('{name}') takes pairs x y, got {len(q)} numbers")
            return None
    elif kind in _MF:
        fl_kind, need, order = _MF[kind]
        if len(p) != need:
            issues.error(item.span, f"{kind} takes {need} parameters, got {len(p)}")
            return None
        q = [p[i] for i in order]
    else:
        issues.error(kspan, f"unknown membership function '{kind}' ('{name}'): a custom function does not map")
        return None
    mapped = _map_term(fl_kind, q)
    if isinstance(mapped, str):
        issues.error(item.span, f"{kind} [{' '.join(fmt(x) for x in p)}] ('{name}') is not mapped: {mapped}")
        return None
    kind_, params = mapped
    if kind in ("linsmf", "linzmf"):  # MATLAB's ramps, as riskdsl's shoulders (the same values)
        kind_, params = ("rshoulder", (p[0], p[1])) if kind == "linsmf" else ("lshoulder", (p[0], p[1]))
        if not p[0] < p[1]:
            issues.error(item.span, f"{kind} ('{name}') needs a < b, got {fmt(p[0])}, {fmt(p[1])}")
            return None
    return Term(name, kind_, params, span)


def _input_mf(item: _Item, lo: float, hi: float, issues: Issues) -> Term | None:
    t = _membership(item, issues)
    if t is not None and t.kind == "trap":
        a, b, c, d = t.params
        # On the input's range (riskdsl clamps to it) a vertical edge at or beyond an end is a shoulder.
        if a == b <= lo:
            return Term(t.name, "lshoulder", (c, d), t.span)
        if c == d >= hi:
            return Term(t.name, "rshoulder", (a, b), t.span)
    return t


def _output_mf(item: _Item, n_inputs: int, issues: Issues) -> OutTerm | None:
    parsed = _mf(item, issues)
    if parsed is None:
        return None
    name, kind, p, kspan = parsed
    span = Span(item.span.file, item.line, item.col, item.line, item.col + len(name) + 2)
    if kind == "constant":
        if len(p) != 1:
            issues.error(item.span, f"'constant' ('{name}') takes one parameter, got {len(p)}")
            return None
        return OutTerm(name, (0.0,) * n_inputs, p[0], span)
    if kind == "linear":
        if len(p) != n_inputs + 1:
            issues.error(item.span, f"'linear' ('{name}') takes {n_inputs + 1} parameters (one per input, then the "
                         f"constant), got {len(p)}")
            return None
        return OutTerm(name, tuple(p[:n_inputs]), p[n_inputs], span)
    issues.error(kspan, f"output function '{kind}' ('{name}') of a Sugeno system: riskdsl's are 'constant' and 'linear'")
    return None


def _numbered(sections: list[_Section], prefix: str) -> list[_Section]:
    found = []
    for s in sections:
        m = re.fullmatch(rf"{prefix}(\d+)", s.name)
        if m:
            found.append((int(m.group(1)), s))
    return [s for _, s in sorted(found, key=lambda x: x[0])]


def read_fis(text: str, file: str) -> tuple[Engine, Issues]:
    """Parse .fis text into an :class:`Engine` (names as written; outputs unclipped, default the
    middle of the range, as MATLAB evaluates them)."""
    issues = Issues()
    sections = _sections(text, file, issues)
    system = next((s for s in sections if s.name == "System"), None)
    engine = Engine("", [], [])
    if system is None:
        issues.error(Span(file, 1, 1, 1, 2), "no [System] section: not a .fis file")
        return engine, issues
    engine.span = system.span
    name = system.get("Name")
    engine.name = _unquote(name.value) if name else ""
    engine.span = name.span if name else system.span
    typ = system.get("Type")
    kind = _unquote(typ.value).lower() if typ else "mamdani"
    if kind not in ("sugeno", "mamdani"):
        issues.error(typ.span if typ else system.span, f"unknown system type '{kind}'")
        return engine, issues
    mamdani = kind == "mamdani"
    methods: dict[str, tuple[str, _Item | None]] = {}
    for key, default in (("AndMethod", "min" if mamdani else "prod"), ("OrMethod", "max" if mamdani else "probor"),
                         ("ImpMethod", "min"), ("AggMethod", "max"),
                         ("DefuzzMethod", "centroid" if mamdani else "wtaver")):
        item = system.get(key)
        methods[key] = (_unquote(item.value) if item else default, item)
    defuzz, dz_item = methods["DefuzzMethod"]
    allowed = _MAMDANI_DEFUZZ if mamdani else _DEFUZZ
    if defuzz not in allowed:
        issues.error(dz_item.span if dz_item else system.span, f"DefuzzMethod '{defuzz}' is not one of a {kind} "
                     f"system's: {', '.join(allowed)}")
        defuzz = allowed[0]
    block = Block("", [], [], span=system.span)
    if mamdani:
        for key, table, attr in (("ImpMethod", _AND, "implication"), ("AggMethod", _OR, "aggregation")):
            value, item = methods[key]
            if value not in table:
                issues.error(item.span if item else system.span, f"{key} '{value}' is not mapped: riskdsl's are "
                             f"{', '.join(table)}")
            elif attr == "implication":
                block.implication = table[value]
    inputs = _numbered(sections, "Input")
    outputs = _numbered(sections, "Output")
    for count_key, found, what in (("NumInputs", inputs, "[Input] sections"), ("NumOutputs", outputs, "[Output] sections")):
        item = system.get(count_key)
        n = _int(item, issues)
        if item is not None and n is not None and n != len(found):
            issues.error(item.span, f"{count_key}={n} but the file has {len(found)} {what}")
    for sec in inputs:
        name_item = sec.get("Name")
        lo, hi = _range(sec, issues)
        terms = [t for it in _mfs(sec, issues) if (t := _input_mf(it, lo, hi, issues))]
        engine.inputs.append(Input(_unquote(name_item.value) if name_item else sec.name, lo, hi, terms, "",
                                   name_item.span if name_item else sec.span))
    n_in = len(engine.inputs)
    agg = _OR.get(methods["AggMethod"][0], "max")
    for sec in outputs:
        name_item = sec.get("Name")
        lo, hi = _range(sec, issues, empty_ok=not mamdani)
        out = Output(_unquote(name_item.value) if name_item else sec.name, lo, hi, lo / 2 + hi / 2, [], False,
                     name_item.span if name_item else sec.span, defuzz=defuzz)
        if mamdani:
            out.kind, out.aggregation = "mamdani", agg
            out.mterms = [t for it in _mfs(sec, issues) if (t := _membership(it, issues))]
        else:
            out.terms = [ot for it in _mfs(sec, issues) if (ot := _output_mf(it, n_in, issues))]
        engine.outputs.append(out)
    if not engine.outputs:
        issues.error(system.span, "the system has no outputs")

    rules = next((s for s in sections if s.name == "Rules"), None)
    uses: dict[str, Span] = {}
    if rules is not None:
        for text_, line, col in rules.raw:
            rule = _rule(text_, Span(file, line, col, line, col + len(text_)), engine, issues, uses)
            if rule is not None:
                block.rules.append(rule)
        item = system.get("NumRules")
        n = _int(item, issues)
        if item is not None and n is not None and n != len(rules.raw):
            issues.error(item.span, f"NumRules={n} but [Rules] has {len(rules.raw)} rules")
    for key, table, word, attr in (("AndMethod", _AND, "AND", "and_op"), ("OrMethod", _OR, "OR", "or_op")):
        value, item = methods[key]
        if value in table:
            setattr(block, attr, table[value])
        elif word in uses:
            issues.error(item.span if item else system.span, f"{key} '{value}' is not mapped: riskdsl's are "
                         f"{', '.join(table)} (a rule joins with {word} at line {uses[word].line})")
    if mamdani:
        issues.warning(dz_item.span if dz_item else system.span, "a Mamdani system is read as FuzzyLite's FisImporter "
                       "reads it: defuzzified over 1000 midpoints of the output's range (MATLAB samples 101 points, "
                       "so its values differ slightly)")
    make_blocks(engine, [block], issues, TOOL)
    return engine, issues


def _range(sec: _Section, issues: Issues, empty_ok: bool = False) -> tuple[float, float]:
    item = sec.get("Range")
    if item is None:
        issues.error(sec.span, f"[{sec.name}] has no Range")
        return math.nan, math.nan
    values = _numbers(item.value, item.span, issues, "Range")
    if values is None or len(values) != 2 or not all(math.isfinite(v) for v in values):
        issues.error(item.span, f"Range: expected [LOW HIGH], two finite numbers, got {item.value}")
        return math.nan, math.nan
    lo, hi = values
    if not (lo <= hi if empty_ok else lo < hi):
        issues.error(item.span, f"Range [{fmt(lo)} {fmt(hi)}]: the lower bound must be below the upper")
    return lo, hi


def _mfs(sec: _Section, issues: Issues) -> list[_Item]:
    mfs = sorted(((int(i.key[2:]), i) for i in sec.items if re.fullmatch(r"MF\d+", i.key)), key=lambda x: x[0])
    count = sec.get("NumMFs")
    n = _int(count, issues)
    if count is not None and n is not None and n != len(mfs):
        issues.error(count.span, f"NumMFs={n} but [{sec.name}] has {len(mfs)} MF lines")
    return [i for _, i in mfs]


_RULE_RE = re.compile(r"([^,]*),([^(]*)\(([^)]*)\)\s*:\s*(\S+)\s*$")


def _rule(text: str, span: Span, e: Engine, issues: Issues, uses: dict[str, Span]) -> Rule | None:
    m = _RULE_RE.fullmatch(text)
    if not m:
        issues.error(span, f"expected a rule 'IN1 IN2 ..., OUT1 ... (WEIGHT) : 1|2', got '{text}'")
        return None

    def codes(group: int) -> list[tuple[float, Span]] | None:
        out = []
        for t in re.finditer(r"\S+", m.group(group)):
            s = Span(span.file, span.line, span.col + m.start(group) + t.start(), span.line,
                     span.col + m.start(group) + t.end())
            try:
                out.append((float(t.group()), s))
            except ValueError:
                issues.error(s, f"'{t.group()}' is not a rule code")
                return None
        return out

    ins, outs = codes(1), codes(2)
    if ins is None or outs is None:
        return None
    if len(ins) != len(e.inputs) or len(outs) != len(e.outputs):
        issues.error(span, f"a rule has a code per input ({len(e.inputs)}) and per output ({len(e.outputs)}), this one "
                     f"{len(ins)} and {len(outs)}")
        return None
    try:
        weight = float(m.group(3))
    except ValueError:
        issues.error(span, f"'{m.group(3).strip()}' is not a rule weight")
        return None
    if not 0 <= weight <= 1:
        issues.error(span, f"rule weight {fmt(weight)} is outside [0, 1]")
        return None
    conn = m.group(4)
    if conn not in ("1", "2"):
        issues.error(span, f"the connection of a rule is 1 (AND) or 2 (OR), got '{conn}'")
        return None
    props: list[ir.Antecedent] = []
    for i, (code, s) in enumerate(ins):
        parsed = _code(code, s, len(e.inputs[i].terms), issues, "input")
        if parsed is None:
            return None
        j, hedges = parsed
        if hedges == ("any",):
            props.append(ir.NotA(ir.Always(s), s) if j < 0 else ir.Always(s))
        elif j:
            props.append(ir.IsIdx(i, abs(j) - 1, j < 0, s, hedges))
    cons: list[tuple[int, int, tuple[str, ...]]] = []
    carried: tuple[str, ...] = ()  # FuzzyLite hedges one running degree, output after output
    for k, (code, s) in enumerate(outs):
        parsed = _code(code, s, len(e.outputs[k].term_names()), issues, "output")
        if parsed is None:
            return None
        j, hedges = parsed
        if j < 0:
            hedges = ("not", *hedges)
        if j and "any" not in hedges:
            carried = hedges = (*hedges, *carried)
        if hedges == ("any",) or "any" in hedges:
            issues.error(s, "the hedge 'any' in a consequent is not mapped")
            return None
        if j:
            cons.append((k, abs(j) - 1, hedges))
    word = "AND" if conn == "1" else "OR"
    ante: ir.Antecedent
    if not props:  # every input is "don't care": 1 under AND, 0 under OR (MATLAB's convention)
        ante = ir.Always(span) if conn == "1" else ir.NotA(ir.Always(span), span)
    else:
        ante = props[0]
        for p in props[1:]:
            ante = ir.AndA(ante, p, span) if conn == "1" else ir.OrA(ante, p, span)
        if len(props) > 1:
            uses.setdefault(word, span)
    return Rule(ante, cons, weight, span) if cons else None


def _code(code: float, span: Span, n_terms: int, issues: Issues, what: str) -> tuple[int, tuple[str, ...]] | None:
    whole = math.trunc(code)
    frac = round(abs(code - whole), 6)
    hedges: tuple[str, ...] = ()
    if frac:
        if frac not in _HEDGE_CODES:
            issues.error(span, f"rule code {fmt(code)}: not a whole number, nor one of FuzzyLite's hedge codes "
                         "(.01 seldom, .05 somewhat, .2 very, .3 extremely, .4 very very, .99 any)")
            return None
        hedges = _HEDGE_CODES[frac]
    if abs(whole) > n_terms:
        issues.error(span, f"rule code {fmt(code)}: the {what} has {n_terms} membership functions")
        return None
    if hedges == ("any",):
        return (-1 if code < 0 else 1), hedges
    if hedges and whole == 0:
        issues.error(span, f"rule code {fmt(code)}: a hedge without a membership function")
        return None
    return int(whole), hedges


def import_fis(path: str | os.PathLike[str]) -> Translation:
    """Translate a MATLAB ``.fis`` file (a Sugeno or Mamdani system) into `.risk` text, checked by riskdsl.

    Raises:
        ImportError_: The file cannot be read, is malformed, or uses what does not map (every
            problem at once, located).
    """
    file, text = read_source(path)
    return import_fis_text(text, file)


def import_fis_text(text: str, file: str) -> Translation:
    engine, issues = read_fis(text, file)
    issues.raise_errors()
    settle_outputs(engine, issues, symmetric=True, tool=TOOL)
    name_scopes(engine, issues, re.sub(r"\W", "_", Path(file).stem))
    for inp in engine.inputs:
        if not inp.terms:
            inp.terms.append(Term("_all", "trap", (inp.lo, inp.lo, inp.hi, inp.hi), inp.span))
    return finish_import(engine, issues, "A MATLAB Fuzzy Logic Toolbox system (.fis) imported by `riskdsl import`.")


# --------------------------------------------------------------------------- writing

_FIS_KIND = {"tri": "trimf", "trap": "trapmf", "sshape": "smf", "zshape": "zmf", "pishape": "pimf",
             "ramp": "rampmf", "rect": "rectmf", "cosine": "cosinemf", "concave": "concavemf", "spike": "spikemf",
             "discrete": "discretemf"}


def _mf_text(t: Term, lo: float, hi: float) -> str:
    p = t.params
    if t.kind == "lshoulder":  # exact on the input's range, which riskdsl clamps to
        m = min(lo, p[0])
        kind, q = "trapmf", (m, m, p[0], p[1])
    elif t.kind == "rshoulder":
        m = max(hi, p[1])
        kind, q = "trapmf", (p[0], p[1], m, m)
    elif t.kind == "gauss":
        kind, q = "gaussmf", (p[1], p[0])
    elif t.kind == "gauss2":
        kind, q = "gauss2mf", (p[1], p[0], p[3], p[2])
    elif t.kind == "gbell":
        kind, q = "gbellmf", p
    elif t.kind == "sigmoid":
        kind, q = "sigmf", p
    elif t.kind in ("sigdiff", "sigprod"):
        kind, q = ("dsigmf" if t.kind == "sigdiff" else "psigmf"), (p[1], p[0], p[2], p[3])
    elif t.kind == "singleton":
        kind, q = "trapmf", (p[0],) * 4
    elif t.kind == "binary":
        kind, q = "binarymf", (p[0], p[0] + p[1])  # FuzzyLite reads the direction's side of the start
    elif t.kind in _FIS_KIND:
        kind, q = _FIS_KIND[t.kind], p
    else:
        kind, q = t.kind, p  # arc, semiellipse: no .fis name; the caller reports it
    return f"'{t.name}':'{kind}',[{' '.join(fmt(x) for x in q)}]"


_NO_FIS = ("arc", "semiellipse")


def _flat(a: ir.Antecedent) -> tuple[str, dict[int, ir.Antecedent]] | None:
    """A negation-normal antecedent as one connective over at most one proposition per input:
    ('and' | 'or' | 'always' | 'never', {input: proposition}); None when it is not one."""
    ops: set[str] = set()
    leaves: list[ir.Antecedent] = []

    def walk(x: ir.Antecedent) -> None:
        if isinstance(x, ir.AndA | ir.OrA):
            ops.add("and" if isinstance(x, ir.AndA) else "or")
            walk(x.left)
            walk(x.right)
        else:
            leaves.append(x)

    walk(a)
    if len(ops) > 1:
        return None
    op = ops.pop() if ops else "and"
    props: dict[int, ir.Antecedent] = {}
    for leaf in leaves:
        if isinstance(leaf, ir.IsIdx):
            if leaf.input in props:
                return None
            props[leaf.input] = leaf
        elif isinstance(leaf, ir.Always):
            if op == "or":
                return "always", {}
        elif op == "and":  # not always
            return "never", {}
    if not props:
        return ("always" if op == "and" else "never"), {}
    return op, props


def _hedged_code(j: int, negated: bool, hedges: tuple[str, ...]) -> str | None:
    """A rule code: the term's number, a hedge's fraction, negative for not (None: no code says it)."""
    frac = _CODE_OF.get(hedges) if hedges else 0.0
    if frac is None:
        return None
    value = j + frac
    return f"{'-' if negated else ''}{fmt(round(value, 2))}"


def write_fis(e: Engine, issues: Issues) -> str:
    """The engine as a MATLAB ``.fis`` file (Version=2.0, Type='sugeno' or 'mamdani')."""
    if len(e.blocks) != 1:
        raise_one = f"a .fis system is one rule block and this engine has {len(e.blocks)} ({', '.join(b.name for b in e.blocks)}): export one with --block NAME"
        issues.error(e.span, raise_one)
        issues.raise_errors()
    b = e.blocks[0]
    defuzz = b.defuzz(e)
    mamdani = defuzz in MAMDANI
    if any(o.kind == "tsukamoto" for o in e.outputs):
        issues.error(e.span, "a Tsukamoto block (outputs with membership terms and a weighted defuzzifier) cannot be "
                     "written in .fis, whose systems are Mamdani or Sugeno (not mapped)")
    if b.activation.kind != "general":
        issues.error(b.span, f"activation {b.activation.kind}: a .fis system activates every rule (not mapped)")
    rev_and = {v: k for k, v in _AND.items()}
    rev_or = {v: k for k, v in _OR.items()}
    imp = rev_and[b.implication] if mamdani else "prod"
    agg = rev_or[e.outputs[b.outputs[0]].aggregation] if mamdani else "sum"
    lines = ["[System]", f"Name='{e.name}'", f"Type='{'mamdani' if mamdani else 'sugeno'}'", "Version=2.0",
             f"NumInputs={len(e.inputs)}", f"NumOutputs={len(e.outputs)}", f"NumRules={len(b.rules)}",
             f"AndMethod='{rev_and[b.and_op]}'", f"OrMethod='{rev_or[b.or_op]}'", f"ImpMethod='{imp}'",
             f"AggMethod='{agg}'", f"DefuzzMethod='{defuzz}'", ""]

    def terms_of(owner: str, terms: list[Term], lo: float, hi: float) -> list[str]:
        out = []
        for j, t in enumerate(terms, 1):
            if t.height != 1.0:
                issues.error(t.span, f"term '{t.name}' of {owner} has the height {fmt(t.height)}: .fis membership "
                             "functions have none (not mapped)", once=False)
            if t.kind in _NO_FIS:
                issues.error(t.span, f"term '{t.name}' of {owner} is a {t.kind}, which has no .fis membership function "
                             "(not mapped)", once=False)
            if t.expr is not None:
                issues.error(t.span, f"term '{t.name}' of {owner} is a function term (fn, FuzzyLite's Function): .fis "
                             "membership functions are MATLAB's kinds with numbers (not mapped)", once=False)
            out.append(f"MF{j}={_mf_text(t, lo, hi)}")
        return out

    for i, inp in enumerate(e.inputs, 1):
        lines += [f"[Input{i}]", f"Name='{inp.name}'", f"Range=[{fmt(inp.lo)} {fmt(inp.hi)}]", f"NumMFs={len(inp.terms)}"]
        lines += terms_of(f"input '{inp.name}'", inp.terms, inp.lo, inp.hi)
        lines.append("")
        if inp.binding:
            issues.warning(inp.span, f"input '{inp.name}' is bound to {inp.binding} in the .risk file; the .fis input "
                           "takes that value")
    for k, out in enumerate(e.outputs):
        lines += [f"[Output{k + 1}]", f"Name='{out.name}'", f"Range=[{fmt(out.lo)} {fmt(out.hi)}]",
                  f"NumMFs={len(out.term_names())}"]
        if out.kind != "tsk":
            lines += terms_of(f"output '{out.name}'", out.mterms, out.lo, out.hi)
        for j, t in enumerate(out.terms, 1):
            if t.reads_outputs():
                issues.error(t.span, f"term '{t.name}' of output '{out.name}' reads output "
                             f"'{e.outputs[t.reads_outputs()[0]].name}': .fis consequents are 'constant' and 'linear' "
                             "functions of the inputs (not mapped)", once=False)
            elif t.expr is not None:
                issues.error(t.span, f"term '{t.name}' of output '{out.name}' is not affine in the inputs: .fis "
                             "consequents are 'constant' and 'linear' (not mapped)", once=False)
            elif t.constant:
                lines.append(f"MF{j}='{t.name}':'constant',[{fmt(t.const)}]")
            else:
                lines.append(f"MF{j}='{t.name}':'linear',[{' '.join(fmt(c) for c in (*t.coeffs, t.const))}]")
        lines.append("")
        mid = out.lo / 2 + out.hi / 2
        if not (out.default == mid):  # riskdsl's weighted sum gives the default too
            issues.warning(out.span, f"output '{out.name}': where no rule fires MATLAB gives the middle of its range, "
                           f"{fmt(mid)}, and riskdsl its default, {fmt(out.default)}")
        if out.locked and out.kind != "mamdani":
            issues.warning(out.span, f"output '{out.name}': riskdsl clips it to [{fmt(out.lo)}, {fmt(out.hi)}] and "
                           "MATLAB does not, so the two differ where its rules reach beyond")
    lines.append("[Rules]")
    for r in b.rules:
        reads = chained(r.antecedent)
        if reads:
            issues.error(reads[0].span, f"the condition reads output '{e.outputs[reads[0].output].name}' (the degrees the "
                         "rules before it gave its terms, FuzzyLite's chaining): a .fis rule reads the inputs only (not "
                         "mapped)", once=False)
            continue
        try:
            flat = _flat(nnf(r.antecedent, b.and_op, b.or_op))
        except Undual as err:
            issues.error(err.span, undual_message(".fis", b.and_op, b.or_op), once=False)
            continue
        if flat is None:
            issues.error(r.span, "a .fis rule joins its conditions with one connective (all AND or all OR) and reads "
                         "each input at most once: this rule cannot be written (not mapped)", once=False)
            continue
        op, props = flat
        codes = []
        for i in range(len(e.inputs)):
            p = props.get(i)
            if p is None:
                codes.append("0")
                continue
            assert isinstance(p, ir.IsIdx)
            code = _hedged_code(p.term + 1, p.negated, tuple(getattr(p, "hedges", ())))
            if code is None:
                issues.error(r.span, f"the hedges {' '.join(p.hedges)} have no .fis rule code (FuzzyLite's codes: one of "
                             "seldom, somewhat, very, extremely, very very)", once=False)
                code = "0"
            codes.append(code)
        outs = ["0"] * len(e.outputs)
        carried: tuple[str, ...] = ()  # what FuzzyLite applies to every later output of the rule
        for k, j, hedges in sorted(r.consequents):
            hedges = tuple(hedges)
            if hedges[len(hedges) - len(carried):] != carried:
                issues.error(r.span, f"the consequent hedges {' '.join(hedges) or '(none)'} of '{e.outputs[k].name}' "
                             "cannot be written: FuzzyLite applies the hedges of a rule's earlier outputs to its later "
                             f"ones ({' '.join(carried)} here)", once=False)
                continue
            hedges, carried = hedges[:len(hedges) - len(carried)], hedges
            negated = bool(hedges) and hedges[0] == "not"
            code = _hedged_code(j + 1, negated, tuple(hedges[1:] if negated else hedges))
            if code is None:
                issues.error(r.span, f"the consequent hedges {' '.join(hedges)} have no .fis rule code", once=False)
                code = "0"
            outs[k] = code
        conn = "2" if op in ("or", "never") else "1"
        lines.append(f"{' '.join(codes)}, {' '.join(outs)} ({fmt(r.weight)}) : {conn}")
    issues.raise_errors()
    return "\n".join(lines) + "\n"


def export_fis(model: ir.Model, block: str | None = None) -> Translation:
    """One block of a checked model as a MATLAB ``.fis`` file.

    Raises:
        ImportError_: No such block (or several and none chosen), or what .fis cannot say.
    """
    issues = Issues()
    e = block_engine(model, block, issues, ".fis")
    return Translation(write_fis(e, issues), tuple(issues.warnings))
