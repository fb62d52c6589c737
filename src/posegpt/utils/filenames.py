"""File names built from class names (sample GIFs, training videos).

Class names are free text: BABEL's hold '/' ("interact with/use object") and spaces,
and a multi-label sample joins several with '+', which can pass the 255 bytes a file name
may have. :func:`slug` turns one into a safe, bounded piece of a file name; the real names
stay in samples.npz, captions and reports.
"""

from __future__ import annotations

import hashlib
import re
import unicodedata
from collections.abc import Sequence

# The longest slug: a file name also holds a prefix (``samples_epoch000_``) and a suffix.
MAX_SLUG_LENGTH = 100
# Characters kept as they are; every run of others becomes one '-'.
_UNSAFE = re.compile(r"[^A-Za-z0-9_+-]+")
_DIGEST_LENGTH = 8


def slug(name: str, max_length: int = MAX_SLUG_LENGTH) -> str:
    """``name`` as a piece of a file name, at most ``max_length`` characters: ASCII
    letters, digits and ``_+-`` only (accents dropped, every other run of characters one
    '-', none leading or trailing; no '.', so a suffix added later is the only one). A
    longer one is cut and ends with a digest of the whole name, so different long names
    keep different slugs; a name with nothing left is its digest."""
    if max_length <= _DIGEST_LENGTH:
        raise ValueError(f"max_length must exceed {_DIGEST_LENGTH}, got {max_length}")
    ascii_name = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    text = _UNSAFE.sub("-", ascii_name).strip("-")
    digest = hashlib.sha1(name.encode()).hexdigest()[:_DIGEST_LENGTH]
    if not text:
        return digest
    if len(text) <= max_length:
        return text
    head = text[: max_length - _DIGEST_LENGTH - 1].rstrip("-")
    return f"{head}-{digest}"


def unique_slugs(names: Sequence[str], max_length: int = MAX_SLUG_LENGTH) -> list[str]:
    """:func:`slug` of each name, where two names would share one (``a/b`` and ``a b``) the
    later one with its position appended, so no file overwrites another."""
    out: list[str] = []
    for i, name in enumerate(names):
        text = slug(name, max_length)
        if text in out:
            text = f"{slug(name, max_length - len(str(i)) - 1)}-{i}"
        out.append(text)
    return out
