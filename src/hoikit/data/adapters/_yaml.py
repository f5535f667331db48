"""A small YAML reader for the configuration files datasets ship (DexYCB's ``meta.yml``,
``intrinsics/*.yml``, ``mano.yml``), used when PyYAML is not installed.

Supports what those files use: block mappings and sequences (``- item``, also at the parent key's
indent as PyYAML writes them), flow collections (``[1, 2]``, ``{fx: 1.0, fy: 2.0}``), plain and
quoted scalars, ``#`` comments, ints, floats, booleans and null. Anchors, tags, multi-line strings
and multiple documents are not supported (a clear error names the line).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

__all__ = ["load_yaml", "parse_yaml"]

_INT = re.compile(r"^[-+]?(0|[1-9][0-9_]*)$")
_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9][0-9_]*(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")


class YAMLError(ValueError):
    pass


def _scalar(s: str) -> Any:
    s = s.strip()
    if s == "" or s in ("~", "null", "Null", "NULL"):
        return None
    if s in ("true", "True", "TRUE"):
        return True
    if s in ("false", "False", "FALSE"):
        return False
    if len(s) >= 2 and s[0] == s[-1] == "'":
        return s[1:-1].replace("''", "'")
    if len(s) >= 2 and s[0] == s[-1] == '"':
        return bytes(s[1:-1], "utf-8").decode("unicode_escape")
    if _INT.match(s):
        return int(s.replace("_", ""))
    if _FLOAT.match(s):
        return float(s.replace("_", ""))
    if s.lower() in (".inf", "+.inf"):
        return float("inf")
    if s.lower() == "-.inf":
        return float("-inf")
    if s.lower() == ".nan":
        return float("nan")
    return s


def _strip_comment(line: str) -> str:
    out, q = [], None
    for i, ch in enumerate(line):
        if q:
            if ch == q:
                q = None
        elif ch in "'\"":
            q = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            break
        out.append(ch)
    return "".join(out).rstrip()


def _split_flow(s: str) -> list[str]:
    parts, depth, q, cur = [], 0, None, []
    for ch in s:
        if q:
            cur.append(ch)
            if ch == q:
                q = None
            continue
        if ch in "'\"":
            q = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    if "".join(cur).strip():
        parts.append("".join(cur))
    return parts


def _split_key(s: str) -> tuple[str, str] | None:
    """``key: rest`` -> (key, rest) when ``s`` starts with a mapping key, else None."""
    q = None
    for i, ch in enumerate(s):
        if q:
            if ch == q:
                q = None
        elif ch in "'\"":
            q = ch
        elif ch in "[{" and i == 0:
            return None
        elif ch == ":" and (i + 1 == len(s) or s[i + 1] in " \t"):
            return str(_scalar(s[:i])), s[i + 1:].strip()
    return None


def _flow(s: str) -> Any:
    s = s.strip()
    if s.startswith("["):
        if not s.endswith("]"):
            raise YAMLError(f"unterminated flow sequence {s!r}")
        return [_flow(p) for p in _split_flow(s[1:-1])]
    if s.startswith("{"):
        if not s.endswith("}"):
            raise YAMLError(f"unterminated flow mapping {s!r}")
        out = {}
        for p in _split_flow(s[1:-1]):
            kv = _split_key(p.strip())
            if kv is None:
                raise YAMLError(f"bad flow mapping entry {p!r}")
            out[kv[0]] = _flow(kv[1])
        return out
    return _scalar(s)


def parse_yaml(text: str) -> Any:
    """Parse one YAML document (the subset described in the module docstring)."""
    lines = []
    for n, raw in enumerate(text.splitlines(), 1):
        if raw.strip() in ("---", "..."):
            continue
        line = _strip_comment(raw.replace("\t", "    "))
        if line.strip():
            lines.append((n, len(line) - len(line.lstrip(" ")), line.strip()))
    pos = 0

    def block(indent: int) -> Any:
        nonlocal pos
        n, ind, s = lines[pos]
        if s.startswith("- ") or s == "-":
            out = []
            while pos < len(lines) and lines[pos][1] == ind and (lines[pos][2].startswith("- ") or lines[pos][2] == "-"):
                n, _, s = lines[pos]
                rest = s[1:].strip()
                pos += 1
                if rest == "":
                    out.append(block(lines[pos][1]) if pos < len(lines) and lines[pos][1] > ind else None)
                elif _split_key(rest) is not None and not rest.startswith(("[", "{")):
                    # "- key: value" starts a mapping item whose other keys are indented further.
                    lines.insert(pos, (n, ind + 2, rest))
                    out.append(block(ind + 2))
                else:
                    out.append(_flow(rest))
            return out
        out = {}
        while pos < len(lines) and lines[pos][1] == ind:
            n, _, s = lines[pos]
            kv = _split_key(s)
            if kv is None:
                raise YAMLError(f"line {n}: expected 'key: value', got {s!r}")
            key, rest = kv
            pos += 1
            if rest == "":
                nxt = lines[pos] if pos < len(lines) else None
                if nxt is not None and (nxt[1] > ind or (nxt[1] == ind and nxt[2].startswith("-"))):
                    out[key] = block(nxt[1])
                else:
                    out[key] = None
            elif rest[0] in "|>&*!":
                raise YAMLError(f"line {n}: YAML feature {rest[0]!r} is not supported by hoikit's reader; install PyYAML")
            else:
                out[key] = _flow(rest)
        if pos < len(lines) and lines[pos][1] > ind:
            raise YAMLError(f"line {lines[pos][0]}: unexpected indentation")
        return out

    if not lines:
        return None
    result = block(lines[0][1])
    if pos != len(lines):
        raise YAMLError(f"line {lines[pos][0]}: could not parse {lines[pos][2]!r}")
    return result


def load_yaml(path: Path) -> Any:
    """Contents of a YAML file: PyYAML's safe loader when installed, else :func:`parse_yaml`."""
    from ._common import DatasetFormatError, require_file

    path = require_file(Path(path), "YAML file")
    text = path.read_text()
    try:
        import yaml  # type: ignore

        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise DatasetFormatError(f"{path} is not valid YAML ({e})") from e
    except ImportError:
        pass
    try:
        return parse_yaml(text)
    except YAMLError as e:
        raise DatasetFormatError(f"{path}: {e}") from e
