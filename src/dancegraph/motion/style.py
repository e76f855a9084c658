"""Style tags of a library's clips, by documented rules from their descriptions.

The rules (:func:`style_from_description`), applied to the registry's description of a
clip (:func:`dancegraph.data.registry_by_sha256`, else by file name), case- and
accent-insensitive, on whole words:

* a word of the ballet vocabulary (:data:`BALLET_WORDS`: pirouette, jeté, arabesque,
  attitude, glissade, rond de jambe, cou-de-pied, pointe, tendu, retiré, coupé,
  plié, relevé, …) means ``"ballet"``;
* ``"salsa"`` means ``"salsa"``;
* anything else (``"walk"``) carries no tag.

A clip's ``"style"`` in the library folder's ``library.json`` (a tag or a list of tags;
``[]`` for none) overrides the rules.

**Modern and ballet cannot be told apart in the shared library.** CMU's subject 05 is
filed by CMU under modern dance, but every description of its dances names ballet steps
(pirouettes, jetés, arabesques): by these rules they are all ``"ballet"``, and no rule
can find the modern material among them. Give ``"style": "modern"`` in ``library.json``
to say otherwise.

Mirrored clips (``NAME~m``, ``graph build --mirror``) carry the tags of ``NAME``.
"""

from __future__ import annotations

import json
import re
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..data import registry_by_sha256, registry_entry
from ..errors import InputError

__all__ = ["BALLET_WORDS", "MIRROR_SUFFIX", "style_from_description", "library_json_styles",
           "clip_styles", "base_clip"]

#: Suffix of a mirrored clip's name.
MIRROR_SUFFIX = "~m"

#: The ballet vocabulary (accents removed, lower case; matched as whole words).
BALLET_WORDS: tuple[str, ...] = (
    "pirouette", "pirouettes", "jete", "jetes", "arabesque", "arabesques", "attitude",
    "glissade", "glissades", "rond de jambe", "cou-de-pied", "pointe", "tendu", "tendue",
    "retire", "coupe", "plie", "plies", "releve", "releves", "pas de bourree", "entrechat",
    "fouette", "fouettes", "battement", "chasse", "sissonne", "assemble", "developpe",
    "port de bras", "en tournant", "en tourant", "grand jete",
)

_SALSA = ("salsa",)


def _fold(text: str) -> str:
    """Lower case without accents."""
    nfkd = unicodedata.normalize("NFKD", text)
    return "".join(c for c in nfkd if not unicodedata.combining(c)).lower()


def _has_word(text: str, words: Sequence[str]) -> bool:
    return any(re.search(rf"(?<![a-z]){re.escape(w)}(?![a-z])", text) for w in words)


def style_from_description(description: str) -> tuple[str, ...]:
    """The style tags the rules give a description.

    Examples
    --------
    >>> style_from_description("dance - small jetés, attitude/arabesque, pirouette")
    ('ballet',)
    >>> style_from_description("salsa dance (subject 60, male lead)")
    ('salsa',)
    >>> style_from_description("walk"), style_from_description("attitudes aside")
    ((), ())
    """
    text = _fold(description)
    tags = []
    if _has_word(text, BALLET_WORDS):
        tags.append("ballet")
    if _has_word(text, _SALSA):
        tags.append("salsa")
    return tuple(tags)


def base_clip(name: str) -> str:
    """A clip's name without the mirror suffix (``"05_02~m"`` -> ``"05_02"``)."""
    return name[:-len(MIRROR_SUFFIX)] if name.endswith(MIRROR_SUFFIX) else name


def library_json_styles(folder: str | Path) -> dict[str, tuple[str, ...]]:
    """The ``"style"`` entries of ``FOLDER/library.json``, by lower-case file stem.

    Only the style is read here (the library loader validates the rest of the file).

    Raises
    ------
    InputError
        Malformed JSON, or a style that is neither a tag nor a list of tags.
    """
    path = Path(folder) / "library.json"
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8-sig"))   # a BOM (Notepad) is fine
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from None
    clips = doc.get("clips", []) if isinstance(doc, dict) else []
    out: dict[str, tuple[str, ...]] = {}
    for k, entry in enumerate(clips if isinstance(clips, list) else []):
        if not isinstance(entry, dict) or "style" not in entry \
                or not isinstance(entry.get("file"), str):
            continue
        st = entry["style"]
        if isinstance(st, str):
            st = [st]
        if not isinstance(st, list) or not all(isinstance(x, str) and x.strip() for x in st):
            raise InputError(f"clips[{k}] ({entry['file']}): style must be a tag or a list "
                             "of tags", path=path)
        out[Path(entry["file"]).stem.lower()] = tuple(x.strip().lower() for x in st)
    return out


def clip_styles(clip_names: Sequence[str], library: Mapping[str, Any] | None = None
                ) -> dict[str, tuple[str, ...]]:
    """Style tags of each clip of a graph.

    Parameters
    ----------
    clip_names : sequence of str
        The graph's clip names (file stems; mirrored clips end in ``~m``).
    library : mapping, optional
        The graph's library identity (``graph.library``: ``folder``, ``files``,
        ``sha256``); its folder's ``library.json`` overrides the rules, its hashes find
        renamed registry files.

    Returns
    -------
    dict
        Clip name -> tags (possibly empty), for every clip.

    Examples
    --------
    >>> clip_styles(["05_01", "05_02", "60_01~m", "mine"])
    {'05_01': (), '05_02': ('ballet',), '60_01~m': ('salsa',), 'mine': ()}
    """
    lib = dict(library or {})
    sha_of = {}
    for f, h in zip(lib.get("files", []) or [], lib.get("sha256", []) or [], strict=False):
        sha_of[Path(str(f)).stem.lower()] = str(h)
    folder = lib.get("folder")
    override = library_json_styles(folder) if folder and Path(folder).is_dir() else {}
    out: dict[str, tuple[str, ...]] = {}
    for name in clip_names:
        base = base_clip(name)
        key = base.lower()
        if key in override:
            out[name] = override[key]
            continue
        entry = registry_by_sha256(sha_of[key]) if key in sha_of else None
        if entry is None or entry.kind != "amc":
            entry = registry_entry(f"{base}.amc")
        out[name] = style_from_description(entry.description) if entry is not None else ()
    return out
