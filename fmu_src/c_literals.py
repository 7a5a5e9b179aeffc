"""Python values as C99 literals, for the C the build generates (the native FMUs' headers, the pythonfmu shim's
defines): one spelling of a string and of a double everywhere."""

from __future__ import annotations


def c_string(text: str) -> str:
    """``text`` as a C string literal: printable ASCII as is, every other byte of its UTF-8, the quote, the backslash
    and ``?`` (no trigraphs) as a three-digit octal escape, so that no following character can extend an escape."""
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        out.append(ch if 32 <= byte < 127 and ch not in '"\\?' else f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def c_real(value) -> str:
    """``value`` as a C99 hexadecimal floating literal: the very double, with no decimal rounding."""
    return float(value).hex()
