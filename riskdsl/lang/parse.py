"""Source text -> syntax tree (:class:`riskdsl.lang.ir.Module`).

Lark's exceptions stop here: syntax errors become :class:`RiskSyntaxError` with the file, line,
column, source line and caret, and what was expected in words rather than terminal names.
"""

from __future__ import annotations

import difflib
import functools
import gc
import math
import os
import re
import stat
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import lark
from lark import Lark, Token, Transformer_NonRecursive, Tree, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError
from lark.parsers.lalr_interactive_parser import InteractiveParser

from riskdsl.lang import ir
from riskdsl.lang.errors import Diagnostic, RiskDslError, RiskSyntaxError, Span, register_source

__all__ = ["parse_text"]


@cache
def _parser() -> Lark:
    return Lark.open("grammar.lark", rel_to=__file__, parser="lalr", propagate_positions=True, cache=_cache_file())


def _cache_file() -> str | bool:
    """Where lark may cache the compiled grammar: a private folder of the user, else nowhere.

    Not lark's ``cache=True``: that is a predictable name in the shared temporary folder, which
    lark unpickles; another local user could plant a file there and run code as whoever runs
    riskdsl next. The cost of no cache is ~0.2 s per process.
    """
    try:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = os.path.join(base, "riskdsl")
        os.makedirs(folder, mode=0o700, exist_ok=True)
        st = os.stat(folder)
    except (OSError, RuntimeError):  # no home, a read-only home
        return False
    if st.st_uid != os.geteuid() or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return False
    # lark keeps the grammar's hash inside and rebuilds the file when the grammar changes.
    return os.path.join(folder, f"grammar-lark{lark.__version__}-py{sys.version_info[0]}{sys.version_info[1]}.cache")


def _tok_span(file: str, tok: Token) -> Span:
    return Span(file, tok.line or 1, tok.column or 1, tok.end_line or tok.line or 1, tok.end_column or tok.column or 1)


# Words for the terminals lark reports as expected.
_TERMINAL_WORDS = {"NAME": "a name", "HEDGE": "a hedge", "NUMBER": "a number", "STRING": "a string", "$END": "end of file"}
# The same terminals as the thing that was found ("unexpected name 'x'").
_FOUND_WORDS = {"NAME": "name", "HEDGE": "hedge", "NUMBER": "number", "STRING": "string"}
# Words that start a declaration: read as a name inside an unclosed block, they hint at a missing '}'.
_DECL_WORDS = frozenset({"use", "scale", "signal", "param", "let", "fis", "matrix", "factor", "risk", "objective", "require", "expect"})


# Keywords matched by a regular expression that looks ahead (grammar.lark): named as written.
_LOOKAHEAD_KEYWORDS = {"_HEIGHT": "height", "IMPLICATION": "implication", "AGGREGATION": "aggregation",
                       "RESOLUTION": "resolution", "ACTIVATION": "activation"}


def _describe(term: str) -> str:
    if term in _TERMINAL_WORDS:
        return _TERMINAL_WORDS[term]
    if term in _LOOKAHEAD_KEYWORDS:
        return f"'{_LOOKAHEAD_KEYWORDS[term]}'"
    pattern = _parser().get_terminal(term).pattern
    return f"'{pattern.value}'" if pattern.type == "str" else term.lower()


def _expected(expected: set[str]) -> str:
    words = sorted({_describe(t) for t in expected})
    if not words:
        return ""
    if len(words) > 8:
        words = words[:8] + ["..."]
    return "; expected " + (words[0] if len(words) == 1 else "one of " + ", ".join(words))


@dataclass
class _Replay:
    """Where a failed parse stopped, found by feeding the tokens again one at a time.

    Lark's own ``expected`` sets come from merged LALR states and list tokens that cannot
    follow (``)`` where no parenthesis is open); the interactive parser's ``accepts()`` at the
    failing state is exact.
    """

    accepts: set[str] = field(default_factory=set)
    prev: Token | None = None  # the last token the parser took
    accepts_before_prev: set[str] = field(default_factory=set)
    open_braces: list[Token] = field(default_factory=list)
    recent: list[Token] = field(default_factory=list)  # the last few tokens the parser took


def _replay(text: str) -> _Replay | None:
    ip = _parser().parse_interactive(text)
    tokens = ip.lexer_thread.lex(ip.parser_state)
    prev: Token | None = None
    before_prev: InteractiveParser | None = None
    braces: list[Token] = []
    recent: list[Token] = []
    while True:
        here = ip.copy(deepcopy_values=False)

        def stop() -> _Replay:
            return _Replay(here.accepts(), prev, before_prev.accepts() if before_prev else set(), braces, recent)

        try:
            tok = next(tokens, None)
            if tok is None:
                ip.feed_eof(prev)
                return None
            ip.feed_token(tok)
        except UnexpectedInput:
            return stop()
        if tok.type == "LBRACE":
            braces.append(tok)
        elif tok.type == "RBRACE" and braces:
            braces.pop()
        recent = [*recent[-3:], tok]
        prev, before_prev = tok, here


def _syntax_error(file: str, text: str, err: UnexpectedInput) -> RiskSyntaxError:
    line, col = err.line, err.column
    replay = _replay(text)
    if isinstance(err, UnexpectedToken) and err.token.type == "$END" or isinstance(err, UnexpectedEOF):
        lines = text.splitlines() or [""]
        line, col = len(lines), len(lines[-1]) + 1
        msg = "unexpected end of file"
        if replay is not None and replay.open_braces and "RBRACE" in replay.accepts:
            brace = replay.open_braces[-1]
            msg += f": the '{{' on line {brace.line} is not closed"
        msg += _expected(replay.accepts if replay else set(err.expected))
        return RiskSyntaxError([Diagnostic("error", msg, Span(file, line, col, line, col + 1))])
    if isinstance(err, UnexpectedToken):
        tok = err.token
        recent = [*(replay.recent if replay else []), tok]
        for i in range(len(recent) - 3):
            # `y is very` concluding a term named `very`, then a rule `x is ...`: the parser took
            # `very` as a hedge, `x` as the term and `is` as the name of the next rule's input.
            is_, word, name, second = recent[i : i + 4]
            if is_.type == "IS" and word.type == "HEDGE" and name.type == "NAME" and str(second) == "is":
                msg = (f"'{word}' is read as a hedge of '{name}' here, so '{name} is' cannot start the next "
                       f"rule; to conclude a term named '{word}', end this rule with 'weight 1' (or make it the "
                       "block's last rule)")
                return RiskSyntaxError([Diagnostic("error", msg, _tok_span(file, word))])
        hedge = _misspelt_hedge(recent)
        if hedge is not None:
            word, close = hedge
            msg = f"unknown hedge '{word}'; did you mean '{close}'?"
            return RiskSyntaxError([Diagnostic("error", msg, _tok_span(file, word))])
        found = _FOUND_WORDS.get(tok.type)
        msg = f"unexpected {found} '{tok}'" if found else f"unexpected {str(tok)!r}"
        msg += _expected(replay.accepts if replay else err.expected)
        prev = replay.prev if replay else None
        if (prev is not None and prev.type == "NAME" and str(prev) in _DECL_WORDS
                and "RBRACE" in replay.accepts_before_prev):  # type: ignore[union-attr]
            msg += f" (is a '}}' missing before '{prev}' on line {prev.line}?)"
        elif any(str(a) == "fn" and str(b) == "(" for a, b in zip(recent[-4:-1], recent[-3:-1])):
            msg += ("; a function term 'fn(EXPR)' is a term of a Mamdani output: the terms of inputs and scales are "
                    "membership functions with numbers as parameters")
        return RiskSyntaxError([Diagnostic("error", msg, _tok_span(file, tok))])
    assert isinstance(err, UnexpectedCharacters)
    ch = text[err.pos_in_stream] if err.pos_in_stream < len(text) else "?"
    if ch == '"':
        msg = "unterminated string: a string must end with '\"' on the line it starts"
    else:
        msg = f"unexpected character {ch!r}" + _expected(replay.accepts if replay else set(err.allowed or ()))
    return RiskSyntaxError([Diagnostic("error", msg, Span(file, line, col, line, col + 1))])


HEDGE_WORDS = ("not", "very", "somewhat", "extremely", "seldom", "any")


def _misspelt_hedge(recent: list[Token]) -> tuple[Token, str] | None:
    """A name right after `is` that another name followed, spelt like a hedge (`x is vary low`):
    the parser read it as the term and failed after the name behind it."""
    for i in range(len(recent) - 2):
        is_, word, after = recent[i : i + 3]
        if is_.type == "IS" and word.type == "NAME" and after.type in ("NAME", "HEDGE"):
            close = difflib.get_close_matches(str(word), HEDGE_WORDS, n=1, cutoff=0.6)
            if close:
                return word, close[0]
    return None


_ESCAPE = re.compile(r"\\(.)")
_COMMENT = re.compile(r"#[^\n]*")
_ESCAPES = {"n": "\n", "t": "\t"}


def _check_error(span: Span, message: str) -> RiskSyntaxError:
    return RiskSyntaxError([Diagnostic("error", message, span)])


class _ToIR(Transformer_NonRecursive[Token, Any]):  # not recursive: long chains (a + b + ...) are deep trees
    """One callback per grammar rule; each builds an IR node with its span."""

    def __init__(self, file: str, text: str) -> None:
        super().__init__()
        self.file = file
        self.text = text

    def _span(self, meta: Any) -> Span:
        if getattr(meta, "empty", True):
            return Span(self.file, 1, 1, 1, 1)
        return Span(self.file, meta.line, meta.column, meta.end_line, meta.end_column)

    def _num(self, tok: Token) -> float:
        value = float(tok)
        if not math.isfinite(value):
            raise _check_error(_tok_span(self.file, tok), f"number {tok} is too large (it overflows to infinity)")
        return value

    def STRING(self, tok: Token) -> Token:  # noqa: N802 (lark terminal callback)
        return tok

    # -- atoms
    def NAME(self, tok: Token) -> ir.Ident:  # noqa: N802 (lark terminal callback)
        return ir.Ident(str(tok), _tok_span(self.file, tok))

    HEDGE = NAME  # a hedge word, where one may stand

    def pos(self, children: list[Token]) -> float:
        return self._num(children[0])

    def neg(self, children: list[Token]) -> float:
        return -self._num(children[0])

    @v_args(meta=True)
    def range(self, meta: Any, children: list[float]) -> tuple[float, float, Span]:
        return children[0], children[1], self._span(meta)

    @v_args(meta=True)
    def unit(self, meta: Any, children: list[Any]) -> str:
        # The unit's source text, without the comments and spaces the lexer skipped inside it
        # (`m / # note` on one line and `s` on the next is `m/s`, not `m/#notes`).
        return "".join(_COMMENT.sub("", self.text[meta.start_pos : meta.end_pos]).split())

    def _string(self, tok: Token) -> str:
        # `\n` and `\t` are a newline and a tab; a backslash before any other character keeps
        # that character (`\"`, `\\`). Not Python's unicode_escape: it garbles non-ASCII text
        # and fails on escapes such as `\x1`.
        return _ESCAPE.sub(lambda m: _ESCAPES.get(m[1], m[1]), str(tok)[1:-1])

    # -- expressions
    @v_args(meta=True)
    def number(self, meta: Any, c: list[Token]) -> ir.Num:
        return ir.Num(self._num(c[0]), self._span(meta))

    @v_args(meta=True)
    def name(self, meta: Any, c: list[ir.Ident]) -> ir.Name:
        return ir.Name(c[0], self._span(meta))

    @v_args(meta=True)
    def attr(self, meta: Any, c: list[ir.Ident]) -> ir.Attr:
        return ir.Attr(c[0], c[1], self._span(meta))

    @v_args(meta=True)
    def call(self, meta: Any, c: list[Any]) -> ir.Call:
        return ir.Call(c[0].name, tuple(a for a in c[1:] if a is not None), self._span(meta))

    def _bin(op: str) -> Any:  # type: ignore[misc]  # noqa: N805 (a decorator factory)
        @v_args(meta=True)
        def build(self: _ToIR, meta: Any, c: list[ir.Expr]) -> ir.BinOp:
            return ir.BinOp(op, c[0], c[1], self._span(meta))  # type: ignore[arg-type]

        return build

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")

    @v_args(meta=True)
    def neg_expr(self, meta: Any, c: list[ir.Expr]) -> ir.Expr:
        if isinstance(c[0], ir.Num):
            return ir.Num(-c[0].value, self._span(meta))
        return ir.Neg(c[0], self._span(meta))

    # -- rules
    @v_args(meta=True)
    def is_(self, meta: Any, c: list[ir.Ident]) -> ir.IsTerm:
        # `x is [not] [HEDGE...] TERM`: every `not` arrives as an Ident named "not" (a_not); a
        # name cannot be "not" there, where the keyword is always allowed.
        words = c[1:-1]
        negated = bool(words) and words[0].name == "not"
        return ir.IsTerm(c[0], c[-1], negated, self._span(meta), tuple(words[1:] if negated else words))

    @v_args(meta=True)
    def a_not(self, meta: Any, c: list[Any]) -> ir.Ident:
        return ir.Ident("not", self._span(meta))

    def c_hedge(self, c: list[Any]) -> ir.Ident:
        word = c[0]  # a HEDGE (already an Ident) or the `not` keyword
        return word if isinstance(word, ir.Ident) else ir.Ident(str(word), _tok_span(self.file, word))

    def c_words(self, c: list[Any]) -> list[ir.Ident]:
        return [c[0], *c[1]] if len(c) == 2 else [c[0]]

    @v_args(meta=True)
    def always(self, meta: Any, c: list[Any]) -> ir.Always:
        return ir.Always(self._span(meta))

    @v_args(meta=True)
    def not_(self, meta: Any, c: list[ir.Antecedent]) -> ir.NotA:
        return ir.NotA(c[0], self._span(meta))

    @v_args(meta=True)
    def and_(self, meta: Any, c: list[ir.Antecedent]) -> ir.AndA:
        return ir.AndA(c[0], c[1], self._span(meta))

    @v_args(meta=True)
    def or_(self, meta: Any, c: list[ir.Antecedent]) -> ir.OrA:
        return ir.OrA(c[0], c[1], self._span(meta))

    @v_args(meta=True)
    def out_is(self, meta: Any, c: list[Any]) -> ir.Consequent:
        words: list[ir.Ident] = c[1]
        return ir.Consequent(c[0], words[-1], None, self._span(meta), tuple(words[:-1]))

    @v_args(meta=True)
    def term_value(self, meta: Any, c: list[ir.Ident]) -> ir.Consequent:
        return ir.Consequent(None, c[0], None, self._span(meta))

    @v_args(meta=True)
    def num_value(self, meta: Any, c: list[Token]) -> ir.Consequent:
        span = self._span(meta)
        return ir.Consequent(None, None, ir.Num(self._num(c[0]), span), span)

    @v_args(meta=True)
    def expr_value(self, meta: Any, c: list[ir.Expr]) -> ir.Consequent:
        return ir.Consequent(None, None, c[0], self._span(meta))

    @v_args(meta=True)
    def rule(self, meta: Any, c: list[Any]) -> ir.Rule:
        weight = c[-1]
        body = c[:-1]
        w = 1.0 if weight is None else self._num(weight)
        w_span = None if weight is None else _tok_span(self.file, weight)
        return ir.Rule(body[0], tuple(body[1:]), w, self._span(meta), w_span)

    # -- declarations
    @v_args(meta=True)
    def use(self, meta: Any, c: list[Token]) -> ir.UseDecl:
        return ir.UseDecl(self._string(c[0]), self._span(meta))

    @v_args(meta=True)
    def term(self, meta: Any, c: list[Any]) -> ir.TermDecl:
        height = c[-1]
        params = tuple(p for p in c[2:-1] if p is not None)
        # The function's span runs from its kind to the closing parenthesis: `trap(...)`.
        end = height[2] if height is not None else (meta.end_line, meta.end_column)
        mf_span = Span(self.file, c[1].span.line, c[1].span.col, *end)
        mf = ir.Membership(c[1].name, params, mf_span, 1.0 if height is None else height[0])
        return ir.TermDecl(c[0], mf, self._span(meta), None if height is None else height[1])

    @v_args(meta=True)
    def height(self, meta: Any, c: list[Any]) -> tuple[float, Span, tuple[int, int]]:
        """(the value, the number's span, where what the clause follows ends)."""
        clause = self.text[meta.start_pos + len("height") : meta.end_pos]
        start = meta.start_pos + len("height") + len(clause) - len(clause.lstrip())
        number = Span(self.file, *self._pos(start), meta.end_line, meta.end_column)
        return c[0], number, self._pos(len(self.text[: meta.start_pos].rstrip()))

    def _pos(self, i: int) -> tuple[int, int]:
        """1-based line and column of offset ``i`` of the text."""
        return self.text.count("\n", 0, i) + 1, i - self.text.rfind("\n", 0, i)

    @v_args(meta=True)
    def scale(self, meta: Any, c: list[Any]) -> ir.ScaleDecl:
        lo, hi, rspan = c[1]
        return ir.ScaleDecl(c[0], lo, hi, tuple(c[2:]), self._span(meta), rspan)

    @v_args(meta=True)
    def signal(self, meta: Any, c: list[Any]) -> ir.SignalDecl:
        unit = next((x for x in c[1:] if isinstance(x, str) and not isinstance(x, Token)), "1")
        doc = next((self._string(x) for x in c[1:] if isinstance(x, Token)), "")
        return ir.SignalDecl(c[0], unit, doc, self._span(meta))

    @v_args(meta=True)
    def param(self, meta: Any, c: list[Any]) -> ir.ParamDecl:
        lo, hi, rspan = c[2]
        default, dspan = c[1]
        unit = c[3] if len(c) > 3 and c[3] is not None else ""
        return ir.ParamDecl(c[0], default, lo, hi, self._span(meta), rspan, dspan, unit)

    @v_args(meta=True)
    def let(self, meta: Any, c: list[Any]) -> ir.LetDecl:
        return ir.LetDecl(c[0], c[1], self._span(meta))

    @v_args(meta=True)
    def setting_key(self, meta: Any, c: list[Token]) -> str:
        return str(c[0])

    @v_args(meta=True)
    def setting(self, meta: Any, c: list[Any]) -> ir.Setting:
        value = c[1]
        span = self._span(meta)
        if isinstance(value, ir.Setting):  # a number or a call, built below without its key
            return ir.Setting(c[0], value.value, span, value.number, value.args)
        return ir.Setting(c[0], value, span)

    @v_args(meta=True)
    def setting_num(self, meta: Any, c: list[float]) -> ir.Setting:
        span = self._span(meta)
        text = "".join(self.text[meta.start_pos : meta.end_pos].split())
        return ir.Setting("", ir.Ident(text, span), span, c[0])

    @v_args(meta=True)
    def setting_call(self, meta: Any, c: list[Any]) -> ir.Setting:
        args = tuple(a for a in c[1:] if a is not None)
        return ir.Setting("", c[0], self._span(meta), None, args)

    @v_args(meta=True)
    def setting_arg(self, meta: Any, c: list[Any]) -> tuple[float | str, Span]:
        value = c[0]
        return (self._string(value) if isinstance(value, Token) else value, self._span(meta))

    @v_args(meta=True)
    def input(self, meta: Any, c: list[Any]) -> ir.InputDecl:
        lo, hi, rspan = c[1]
        rest = c[2:]
        unit = rest.pop(0) if rest and isinstance(rest[0], str) else "1"
        binding = rest.pop(0)
        terms = tuple(t for t in rest if isinstance(t, ir.TermDecl))
        return ir.InputDecl(c[0], lo, hi, unit, binding, terms, self._span(meta), rspan)

    @v_args(meta=True)
    def out_term(self, meta: Any, c: list[Any]) -> ir.OutTermDecl:
        height = c[2]
        if height is None:
            return ir.OutTermDecl(c[0], c[1], self._span(meta))
        return ir.OutTermDecl(c[0], c[1], self._span(meta), height[0], height[1])

    @v_args(meta=True)
    def nan(self, meta: Any, c: list[Any]) -> tuple[float, Span]:
        return (math.nan, self._span(meta))

    def unclipped(self, c: list[Any]) -> bool:
        return True

    @v_args(meta=True)
    def output(self, meta: Any, c: list[Any]) -> ir.OutputDecl:
        lo, hi, rspan = c[1]
        rest = c[2:]
        unit = rest.pop(0) if rest and isinstance(rest[0], str) else "1"
        default, dspan = rest.pop(0) or (None, None)
        clip = rest.pop(0) is None
        return ir.OutputDecl(c[0], lo, hi, unit, default, tuple(rest), self._span(meta), rspan, dspan, clip)

    def rules(self, c: list[ir.Rule]) -> tuple[str, tuple[ir.Rule, ...]]:
        return ("rules", tuple(c))

    @v_args(meta=True)
    def fis(self, meta: Any, c: list[Any]) -> ir.FisDecl:
        items = c[1:]
        rules = tuple(r for it in items if isinstance(it, tuple) for r in it[1])
        return ir.FisDecl(
            c[0],
            tuple(i for i in items if isinstance(i, ir.Setting)),
            tuple(i for i in items if isinstance(i, ir.InputDecl)),
            tuple(i for i in items if isinstance(i, ir.OutputDecl)),
            rules,
            self._span(meta),
        )

    @v_args(meta=True)
    def matrix(self, meta: Any, c: list[Any]) -> ir.MatrixDecl:
        name, row_scale, col_scale, (lo, hi, rspan) = c[:4]
        settings = tuple(x for x in c[4:] if isinstance(x, ir.Setting))
        cells = [x for x in c[4:] if not isinstance(x, ir.Setting)]
        # The body is a flat run of names and numbers: the leading names are the column
        # headers, except the last, which labels the first row (LALR(1) cannot split them).
        n_head = 0
        while n_head < len(cells) and isinstance(cells[n_head], ir.Ident):
            n_head += 1
        span = self._span(meta)
        if n_head == len(cells) or n_head < 2:
            raise _check_error(span, f"matrix '{name.name}' needs a header of column names and rows of numbers")
        columns = tuple(cells[: n_head - 1])
        rows: list[ir.MatrixRow] = []
        i = n_head - 1
        while i < len(cells):
            label = cells[i]
            j = i + 1
            values: list[tuple[float, Span]] = []
            while j < len(cells) and not isinstance(cells[j], ir.Ident):
                values.append(cells[j])
                j += 1
            rows.append(ir.MatrixRow(label, tuple(values), label.span))
            i = j
        return ir.MatrixDecl(name, row_scale, col_scale, lo, hi, settings, columns, tuple(rows), span, rspan)

    @v_args(meta=True)
    def cell_num(self, meta: Any, c: list[Token]) -> tuple[float, Span]:
        # A leading '-' puts the number token right of where the cell starts.
        value = self._num(c[0])
        return (-value if meta.column < c[0].column else value, self._span(meta))

    @v_args(meta=True)
    def factor_kind(self, meta: Any, c: list[Token]) -> str:
        return str(c[0])

    def likelihood(self, c: list[ir.Rule]) -> tuple[str, tuple[ir.Rule, ...]]:
        return ("likelihood", tuple(c))

    def severity(self, c: list[Any]) -> tuple[str, tuple[ir.Ident, ...], tuple[ir.Rule, ...]]:
        return ("severity", tuple(x for x in c if isinstance(x, ir.Ident)), tuple(x for x in c if isinstance(x, ir.Rule)))

    def via(self, c: list[ir.Ident]) -> tuple[str, ir.Ident]:
        return ("via", c[0])

    @v_args(meta=True)
    def factor(self, meta: Any, c: list[Any]) -> ir.FactorDecl:
        name, kind, label = c[0], c[1], self._string(c[2])
        items = c[3:]
        tagged = [i for i in items if isinstance(i, tuple)]
        sev = [t for t in tagged if t[0] == "severity"]
        return ir.FactorDecl(
            name,
            kind,  # type: ignore[arg-type]
            label,
            tuple(i for i in items if isinstance(i, ir.Setting)),
            tuple(i for i in items if isinstance(i, ir.InputDecl)),
            tuple(t[1] for t in tagged if t[0] == "likelihood"),
            sev[0][1] if sev else (),
            tuple(t[2] for t in sev),
            tuple(t[1] for t in tagged if t[0] == "via"),
            self._span(meta),
        )

    def all_factors(self, c: list[Any]) -> None:
        return None

    def risk_args(self, c: list[Any]) -> tuple[ir.Ident, ...] | None:
        return None if c == [None] else tuple(c)

    @v_args(meta=True)
    def risk(self, meta: Any, c: list[Any]) -> ir.RiskDecl:
        base = None if c[2] is None else self._num(c[2])
        return ir.RiskDecl(c[0], c[1], base, self._span(meta))

    @v_args(meta=True)
    def objective(self, meta: Any, c: list[Any]) -> ir.ObjectiveDecl:
        return ir.ObjectiveDecl(c[0], c[1], self._span(meta))

    @v_args(meta=True)
    def require(self, meta: Any, c: list[Any]) -> ir.RequireDecl:
        return ir.RequireDecl(c[0], c[1], c[2], c[3], self._span(meta))

    def cmp(self, c: list[Token]) -> str:
        return str(c[0])

    ecmp = cmp

    def direction(self, c: list[Token]) -> bool:
        return str(c[0]) == "increasing"

    def within(self, c: list[Token]) -> tuple[str, float]:
        return ("within", self._num(c[0]))

    def at(self, c: list[Any]) -> tuple[str, tuple[tuple[ir.Ident, float], ...]]:
        return ("at", tuple(c))

    def assign(self, c: list[Any]) -> tuple[ir.Ident, float]:
        return (c[0], c[1])

    def region(self, c: list[ir.Cond]) -> tuple[str, tuple[ir.Cond, ...]]:
        return ("when", tuple(c))

    @v_args(meta=True)
    def cond_cmp(self, meta: Any, c: list[Any]) -> ir.Cond:
        lo, hi = (c[2], math.inf) if c[1] == ">=" else (-math.inf, c[2])
        return ir.Cond(c[0], lo, hi, self._span(meta))

    @v_args(meta=True)
    def cond_in(self, meta: Any, c: list[Any]) -> ir.Cond:
        lo, hi, _ = c[1]
        return ir.Cond(c[0], lo, hi, self._span(meta))

    @staticmethod
    def _clauses(c: list[Any]) -> dict[str, Any]:
        return {x[0]: x[1] for x in c if isinstance(x, tuple) and len(x) == 2 and isinstance(x[0], str)}

    def expect_cmp(self, c: list[Any]) -> dict[str, Any]:
        return {"kind": "cmp", "left": c[0], "op": c[1], "right": c[2], **self._clauses(c[3:])}

    def expect_monotone(self, c: list[Any]) -> dict[str, Any]:
        return {"kind": "monotone", "left": c[0], "increasing": c[1], "var": c[2], **self._clauses(c[3:])}

    def expect_covers(self, c: list[Any]) -> dict[str, Any]:
        return {"kind": "covers", "block": c[0], "var": c[1]}

    def expect_fires(self, c: list[Any]) -> dict[str, Any]:
        return {"kind": "fires", "block": c[0], **self._clauses(c[1:])}

    def expect_same(self, c: list[Any]) -> dict[str, Any]:
        return {"kind": "same", "left": c[0], "other": self._string(c[1]), **self._clauses(c[2:])}

    @v_args(meta=True)
    def expect(self, meta: Any, c: list[Any]) -> ir.ExpectDecl:
        p = c[1]
        return ir.ExpectDecl(c[0], p["kind"], p.get("left"), p.get("op"), p.get("right"), p.get("var"),
                             p.get("increasing", True), p.get("block"), p.get("other"), p.get("at", ()),
                             p.get("within"), p.get("when", ()), self._span(meta))

    def start(self, c: list[ir.Decl]) -> tuple[ir.Decl, ...]:
        return tuple(c)


def parse_text(text: str, file: str) -> ir.Module:
    """Parse the text of one `.risk` file.

    Args:
        text: The source.
        file: The path used in spans and messages.

    Raises:
        RiskSyntaxError: The text does not follow the grammar.
    """
    register_source(file, text)
    if len(text) <= _CACHED_TEXT:
        return _parse_cached(text, file)
    with no_gc():
        return _parse(text, file)


# A model's `use`d files are parsed again by every load that reads them (the fuzz tests check
# ~150 mutants of a file that uses two unchanged ones: 25 of their 41 s went to lark). The tree
# is frozen, so equal (text, file) pairs share it; large texts are not kept (100k rules: 0.5 GB).
_CACHED_TEXT = 256 * 1024


@functools.lru_cache(maxsize=64)
def _parse_cached(text: str, file: str) -> ir.Module:
    with no_gc():
        return _parse(text, file)


@contextmanager
def no_gc() -> Iterator[None]:
    """Suspend the cyclic garbage collector (reference counting still frees everything).

    Parsing and checking allocate millions of small objects and no reference cycles: the
    collector's repeated passes over them made checking 100,000 rules 2.7 times slower.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _parse(text: str, file: str) -> ir.Module:
    try:
        tree = _parser().parse(text)
    except UnexpectedInput as err:
        raise _syntax_error(file, text, err) from None
    try:
        tree = _mark_cells(tree, file)
        decls = _ToIR(file, text).transform(tree)
    except VisitError as err:
        # Our own errors raised inside callbacks arrive wrapped by lark.
        if isinstance(err.orig_exc, RiskDslError):
            raise err.orig_exc from None
        if isinstance(err.orig_exc, RecursionError):
            raise _too_deep(file) from None
        raise
    except RecursionError:
        raise _too_deep(file) from None
    return ir.Module(file, decls)


def _too_deep(file: str) -> RiskSyntaxError:
    # Lark's tree walks recurse once per nesting level; Python's stack ends near a thousand.
    return _check_error(Span(file, 1, 1, 1, 1), "expressions or rules are nested too deeply (hundreds of levels) to compile")


MAX_DEPTH = 256
"""Deepest nesting of the syntax tree: operators, calls and rule connectives, each operator of
a chain counting once (``x + x + ... + x`` of 250 terms is 249 deep), plus a few levels of
declarations. Every backend walks expressions recursively; this keeps them far from Python's
recursion limit."""


def _mark_cells(tree: Tree[Token], file: str) -> Tree[Token]:
    """Give the numbers of matrix bodies, param defaults and output defaults their spans
    (``pos``/``neg`` lose them otherwise), and reject trees deeper than MAX_DEPTH.

    One pass without recursion (a deep tree is the very thing to reject) and without
    ``iter_subtrees``, which orders every node first.
    """
    # (node, its depth, the outermost operator above it: where a too-deep error points)
    stack: list[tuple[Tree[Token], int, Tree[Token] | None]] = [(tree, 1, None)]
    while stack:
        node, depth, top = stack.pop()
        if top is None and node.data in _NESTING:
            top = node
        if depth > MAX_DEPTH:
            at = (top or node).meta
            raise _check_error(Span(file, at.line, at.column, at.line, at.column + 1),
                               f"expression nested too deeply: more than {MAX_DEPTH} levels of operators (each "
                               "operator of a chain like a + b + c is one level); split it with 'let'")
        marks = node.data in ("matrix", "param", "output")
        for i, child in enumerate(node.children):
            if isinstance(child, Tree):
                if marks and child.data in ("pos", "neg"):
                    node.children[i] = Tree("cell_num", child.children, child.meta)
                stack.append((child, depth + 1, top))
    return tree


# Tree nodes that nest: arithmetic, calls, rule connectives.
_NESTING = frozenset({"add", "sub", "mul", "div", "pow", "neg_expr", "call", "or_", "and_", "not_"})

