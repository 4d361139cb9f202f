"""XML from untrusted files (URDFs, COLLADA meshes), parsed one way.

:func:`parse` reads the bytes (or text) with lxml, entity substitution, DTD loading and
network access off, in whatever encoding the document declares (UTF-7, UTF-16 ...), and
refuses any DOCTYPE or entity reference: a check run on one decoding (the UTF-8 text) while
another reader honours the declared encoding could otherwise be bypassed. Callers turn an
:class:`XmlRefused` into their own typed error.
"""

from __future__ import annotations

import re
from typing import Any

from lxml import etree

from .errors import clip

#: A leading XML declaration (``<?xml version="1.0" encoding="..."?>``) of a text.
DECLARATION = re.compile(r"\A\ufeff?\s*<\?xml\b[^>]*\?>")
_ENCODING = re.compile(r"""encoding\s*=\s*["']([^"']*)["']""")
#: Encodings whose declaration agrees with reading the bytes as UTF-8.
UTF8_NAMES = frozenset({"utf-8", "utf8", "us-ascii", "ascii"})
_DOCTYPE = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


class XmlRefused(Exception):
    """The document is malformed, too deep, or declares a DOCTYPE or entities.

    Attributes:
        problem: What is wrong, one line.
        kind: ``"malformed"``, ``"depth"`` or ``"doctype"``.
    """

    def __init__(self, kind: str, problem: str) -> None:
        self.kind = kind
        self.problem = problem
        super().__init__(problem)


def declared_encoding(text: str) -> str | None:
    """The encoding a text's XML declaration names (lower case), or None."""
    match = DECLARATION.match(text)
    if match is None:
        return None
    enc = _ENCODING.search(match.group(0))
    return enc.group(1).strip().lower() if enc else None


def strip_declaration(text: str) -> str:
    """The text without its leading XML declaration (lxml refuses one in a ``str``)."""
    return DECLARATION.sub("", text, count=1).lstrip("\ufeff")


def doctype_line(text: str) -> tuple[str, int] | None:
    """(``"DOCTYPE"`` or ``"ENTITY"``, its line) of the first declaration in a text, if any."""
    match = _DOCTYPE.search(text)
    if match is None:
        return None
    return match.group(1).upper(), text.count("\n", 0, match.start()) + 1


def parse(data: bytes | str, *, huge: bool = False) -> Any:
    """Parse a document safely; return its root element (an lxml element).

    Bytes are decoded as the document declares (BOM, ``encoding=``); a ``str`` is taken as
    already decoded (its declaration, if any, is ignored).

    Args:
        data: The document.
        huge: Lift libxml2's bounds on depth (256) and text-node size (10 MB): for meshes,
            whose size the caller bounds.

    Raises:
        XmlRefused: Malformed XML (or an unsupported encoding), nesting deeper than 256 levels
            (without ``huge``), or a DOCTYPE / entity declaration or reference.
    """
    parser = etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=huge,
        collect_ids=False,
    )
    source = strip_declaration(data) if isinstance(data, str) else data
    try:
        root = etree.fromstring(source, parser)
    except etree.XMLSyntaxError as exc:
        message = clip(str(exc))
        if "Excessive depth" in message:
            raise XmlRefused("depth", message) from exc
        if "Entity" in message and "not defined" in message:
            raise XmlRefused("doctype", f"an undefined entity reference ({message})") from exc
        raise XmlRefused("malformed", f"malformed XML ({message})") from exc
    except (ValueError, LookupError, etree.LxmlError) as exc:
        raise XmlRefused("malformed", f"malformed XML ({clip(str(exc))})") from exc
    if root is None:
        raise XmlRefused("malformed", "malformed XML (no root element)")
    info = root.getroottree().docinfo
    if info.doctype or info.internalDTD is not None or info.externalDTD is not None:
        raise XmlRefused("doctype", "a DOCTYPE declaration")
    for _ in root.iter(etree.Entity):
        raise XmlRefused("doctype", "an entity reference")
    return root


def utf8_view(data: bytes) -> str | None:
    """The bytes as UTF-8 text when every reader decodes them that way, else None.

    That is: valid UTF-8 (a UTF-8 byte-order mark dropped), no NUL character (UTF-16 and
    UTF-32 without a byte-order mark look like that) and no XML declaration naming another
    encoding.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return None
    if "\x00" in text:
        return None
    enc = declared_encoding(text)
    if enc is not None and enc not in UTF8_NAMES:
        return None
    return text


def serialise(root: Any) -> str:
    """An lxml element as text, without an XML declaration (what every reader agrees on)."""
    return str(etree.tostring(root, encoding="unicode"))


__all__ = [
    "DECLARATION",
    "UTF8_NAMES",
    "XmlRefused",
    "declared_encoding",
    "doctype_line",
    "parse",
    "serialise",
    "strip_declaration",
    "utf8_view",
]
