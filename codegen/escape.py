r"""Escaping of untrusted spec text for each language of a generated file.

A spec is untrusted input. Every piece of its text that reaches a generated file (the
summary, the spec's file name, names in comments) goes through exactly one function of
this module for the target language; templates apply them as Jinja filters (see
``backends.common.environment``). Names additionally pass :func:`codegen.spec.names.name_problem`, so escaping is
the second line of defence for them.

Examples
--------
>>> print(py_literal('C:\\Nav "x"'))
"C:\\Nav \"x\""
>>> c_comment("x */ #include <evil.h>")
'x * / #include <evil.h>'
"""

from __future__ import annotations

import json

__all__ = ["c_comment", "c_string", "line_comment", "printable_ascii", "py_docstring_text",
           "py_literal", "xml_attr", "xml_comment"]


def printable_ascii(text: str) -> str:
    r"""One printable-ASCII line: control and non-ASCII characters as ``\xNN``/``\uNNNN``."""
    out = []
    for ch in str(text):
        o = ord(ch)
        if 0x20 <= o < 0x7F:
            out.append(ch)
        elif o <= 0xFF:
            out.append(f"\\x{o:02x}")
        elif o <= 0xFFFF:
            out.append(f"\\u{o:04x}")
        else:
            out.append(f"\\U{o:08x}")
    return "".join(out)


def py_literal(text: str) -> str:
    """A Python string literal (ASCII, one line) whose value is ``text``."""
    return json.dumps(str(text), ensure_ascii=True)


def py_docstring_text(text: str) -> str:
    """``text`` for the inside of a ``\"\"\"`` docstring: backslashes and quotes escaped, one
    printable-ASCII line, so it can neither end the string nor form an escape."""
    body = str(text).replace("\\", "\\\\").replace('"', '\\"')
    return printable_ascii(body)


def line_comment(text: str) -> str:
    """The body of a ``#`` or ``//`` comment line: one printable-ASCII line that cannot end
    in a line splice (backslash) nor hold a C trigraph."""
    body = printable_ascii(str(text)).replace("\\", "/")
    return body.replace("??", "?_?")


def c_comment(text: str) -> str:
    """The body of a C ``/* */`` comment: as :func:`line_comment`, and no ``*/`` or ``/*``."""
    body = line_comment(text)
    while "*/" in body or "/*" in body:
        body = body.replace("*/", "* /").replace("/*", "/ *")
    return body


def c_string(text: str) -> str:
    """A C string literal whose bytes are the UTF-8 encoding of ``text``."""
    out = ['"']
    for b in str(text).encode("utf-8"):
        ch = chr(b)
        if ch in '"\\?':
            out.append("\\" + ch)
        elif 0x20 <= b < 0x7F:
            out.append(ch)
        else:
            out.append(f"\\{b:03o}")
    out.append('"')
    return "".join(out)


def xml_attr(text: str) -> str:
    """The value of a double-quoted XML attribute (or element text) of a UTF-8 document:
    one line, ``& < > " '`` as character entities, and every character XML 1.0 cannot hold
    or that would break the line (controls, surrogates) as a visible ``\\xNN``/``\\uNNNN``."""
    out = []
    for ch in str(text):
        o = ord(ch)
        if o < 0x20 or 0x7F <= o < 0xA0 or 0xD800 <= o <= 0xDFFF or o in (0xFFFE, 0xFFFF):
            out.append(printable_ascii(ch))
        else:
            out.append({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;",
                        "'": "&apos;"}.get(ch, ch))
    return "".join(out)


def xml_comment(text: str) -> str:
    """The body of an XML ``<!-- -->`` comment: one printable-ASCII line without ``--``
    and not ending in ``-`` (either would end or break the comment)."""
    body = printable_ascii(str(text))
    while "--" in body:
        body = body.replace("--", "- -")
    return body + " " if body.endswith("-") else body
