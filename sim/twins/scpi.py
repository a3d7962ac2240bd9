"""A small SCPI (IEEE 488.2) command parser, as instruments implement it.

Headers are matched node by node against long/short forms (``SOURce`` matches SOUR and
SOURCE in any case); ``[:NODE]`` marks optional nodes. A message splits on ``;`` outside
quotes; a command without a leading colon after ``;`` is relative to the previous
command's path, and common commands (``*IDN?``) never change that path.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

ERRORS = {
    0: "No error",
    -100: "Command error",
    -102: "Syntax error",
    -104: "Data type error",
    -108: "Parameter not allowed",
    -109: "Missing parameter",
    -113: "Undefined header",
    -221: "Settings conflict",
    -222: "Data out of range",
    -224: "Illegal value",
    -225: "Out of memory",
    -350: "Queue overflow",
    -410: "Query INTERRUPTED",
}


class ScpiError(Exception):
    """An error that the instrument puts in its queue: SCPI code and message."""

    def __init__(self, code: int, detail: str = "") -> None:
        super().__init__(code, detail)
        self.code = code
        self.message = ERRORS.get(code, "Error") + (f"; {detail}" if detail else "")


def _node_forms(node: str) -> tuple[str, str]:
    short = "".join(ch for ch in node if ch.isupper() or ch.isdigit() or ch == "*")
    return short.upper(), node.upper()


@dataclass
class Pattern:
    """One header pattern, e.g. ``:SOURce:CURRent[:LEVel][:IMMediate]`` (query or not)."""

    nodes: list[tuple[str, str, bool]]  # (short, long, optional)
    query: bool
    handler: Callable[[list[str]], str | None]

    @classmethod
    def parse(cls, spec: str, handler: Callable[[list[str]], str | None]) -> Pattern:
        query = spec.endswith("?")
        spec = spec.rstrip("?")
        nodes = []
        for opt, name in re.findall(r"(\[?):?([A-Za-z0-9*]+)\]?", spec):
            short, long = _node_forms(name)
            nodes.append((short, long, bool(opt)))
        return cls(nodes, query, handler)

    def match(self, words: list[str]) -> bool:
        def rec(i: int, j: int) -> bool:
            if j == len(self.nodes):
                return i == len(words)
            short, long, optional = self.nodes[j]
            if i < len(words) and words[i] in (short, long):
                if rec(i + 1, j + 1):
                    return True
            return optional and rec(i, j + 1)

        return rec(0, 0)


def split_message(message: str) -> list[str]:
    """Split on ``;`` outside single or double quotes."""
    parts, cur, quote = [], [], ""
    for ch in message:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
            cur.append(ch)
        elif ch == ";":
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    if quote:
        raise ScpiError(-102, "unterminated string")
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def split_params(text: str) -> list[str]:
    """Comma-separated parameters; quoted strings keep their commas and lose their quotes."""
    text = text.strip()
    if not text:
        return []
    out, cur, quote = [], [], ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
            else:
                cur.append(ch)
        elif ch in "'\"":
            quote = ch
        elif ch == ",":
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


class ScpiParser:
    """Dispatches SCPI messages to handlers; errors go to ``on_error(code, message)``."""

    def __init__(self, on_error: Callable[[int, str], None]) -> None:
        self.patterns: list[Pattern] = []
        self.on_error = on_error
        # header words -> the pattern they match (or None): an instrument polled for a week
        # asks the same few headers millions of times
        self._found: dict[tuple[tuple[str, ...], bool], Pattern | None] = {}

    def add(self, spec: str, handler: Callable[[list[str]], str | None]) -> None:
        self.patterns.append(Pattern.parse(spec, handler))
        self._found.clear()

    def _find(self, words: list[str], query: bool) -> Pattern | None:
        key = (tuple(words), query)
        try:
            return self._found[key]
        except KeyError:
            pat = next((p for p in self.patterns if p.query == query and p.match(words)), None)
            if len(self._found) < 4096:
                self._found[key] = pat
            return pat

    def execute(self, message: str) -> str | None:
        """Run every command of a message; the replies of its queries joined by ``;``."""
        replies: list[str] = []
        try:
            commands = split_message(message)
        except ScpiError as exc:
            self.on_error(exc.code, exc.message)
            return None
        prefix: list[str] = []
        for cmd in commands:
            if not cmd:
                continue
            m = re.match(r"^(:?)([A-Za-z0-9:*]+)(\?)?(?:\s+(.*))?$", cmd)
            if not m:
                self.on_error(-102, ERRORS[-102])
                break
            colon, header, q, params = m.groups()
            words = [w.upper() for w in header.split(":") if w]
            if not words:
                self.on_error(-102, ERRORS[-102])
                break
            common = words[0].startswith("*")
            full = words if (colon or common or not prefix) else prefix + words
            query = bool(q)
            pat = self._find(full, query)
            if pat is None and full is not words:
                full = words
                pat = self._find(full, query)
            if pat is None:
                self.on_error(-113, ERRORS[-113])
                break
            if not common:
                prefix = full[:-1]
            try:
                reply = pat.handler(split_params(params or ""))
            except ScpiError as exc:
                self.on_error(exc.code, exc.message)
                break
            if query and reply is not None:
                replies.append(reply)
        return ";".join(replies) if replies else None
