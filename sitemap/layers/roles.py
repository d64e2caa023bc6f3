"""Roles of drawn areas, their mask codes and precedence, and reading them from names.

Users name polygons the way they talk: ``dig``, ``Dig depth = 1.2 m``, ``no-go``,
``No_Go Zaun``, ``temp. dump``. A role is found as a whole word or phrase
(case-insensitive; ``-``, ``_``, ``.`` count as spaces) in a placemark's name, else
in the nearest enclosing folder's name. When a name holds several role words, the
first one wins (``no-go Zaun`` is no-go), and at one position the longest phrase
wins (``temp dump`` is neutral, ``no dump`` is no-dump, not dump).

Besides English, a few words of the languages of Swiss sites (the paper's) are
known, because German/French/Italian folder names such as ``Aushub`` are what
Google Earth users there type; the list is short and documented in docs/layers.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np


class Role(StrEnum):
    DIG = "dig"
    DUMP = "dump"  # permanent dump
    NEUTRAL = "neutral"  # temporary dump; digging allowed
    NODUMP = "nodump"  # drive allowed, nothing dumped
    NOGO = "nogo"  # no dig, no dump, no drive
    OBSTACLE = "obstacle"  # a thing standing there (fence, wall...): no-go and occupied


class MaskCode(IntEnum):
    """Codes of band ``excavation_mask`` (CONTRACTS.md §4)."""

    OUTSIDE = 0
    DIG = 1
    DUMP = 2
    NEUTRAL = 3
    NOGO = 4
    BOUNDARY = 5
    NODUMP = 6


ROLE_CODE: dict[Role, MaskCode] = {
    Role.DIG: MaskCode.DIG,
    Role.DUMP: MaskCode.DUMP,
    Role.NEUTRAL: MaskCode.NEUTRAL,
    Role.NODUMP: MaskCode.NODUMP,
    Role.NOGO: MaskCode.NOGO,
    Role.OBSTACLE: MaskCode.NOGO,
}

# Where areas overlap, later entries overwrite earlier ones (lowest first). No-go and
# obstacles win over everything: they protect people and things. Dig wins over the
# dump kinds: the design says this soil goes. No-dump wins over dump and neutral: a
# prohibition beats a permission. The boundary band (code 5) is laid between
# no-dump and dig, but only on cells that would be outside, dump or neutral.
PRECEDENCE: tuple[MaskCode, ...] = (
    MaskCode.OUTSIDE,
    MaskCode.NEUTRAL,
    MaskCode.DUMP,
    MaskCode.NODUMP,
    MaskCode.BOUNDARY,
    MaskCode.DIG,
    MaskCode.NOGO,
)
BOUNDARY_OVERRIDES: frozenset[MaskCode] = frozenset({MaskCode.OUTSIDE, MaskCode.DUMP, MaskCode.NEUTRAL})

# Spellings, after normalisation (lower case, '-', '_', '.' -> space, spaces collapsed).
SPELLINGS: dict[Role, tuple[str, ...]] = {
    Role.DIG: (
        "dig",
        "digging",
        "excavate",
        "excavation",
        "excavation area",
        "cut",
        "pit",
        "trench",
        "aushub",
        "abtrag",  # de
        "fouille",
        "déblai",
        "deblai",  # fr
        "scavo",  # it
    ),
    Role.DUMP: (
        "dump",
        "permanent dump",
        "dump area",
        "spoil",
        "fill",
        "deponie",
        "schüttung",  # de
        "dépôt",
        "remblai",  # fr
        "deposito",  # it
    ),
    Role.NEUTRAL: (
        "neutral",
        "temp dump",
        "temporary dump",
        "temp storage",
        "temporary storage",
        "stockpile",
        "zwischenlager",  # de
        "dépôt temporaire",  # fr
    ),
    Role.NODUMP: (
        "nodump",
        "no dump",
        "no dumping",
        "do not dump",
        "dont dump",
        "keine deponie",
        "schüttverbot",  # de
    ),
    Role.NOGO: (
        "nogo",
        "no go",
        "no go zone",
        "keep out",
        "exclusion",
        "forbidden",
        "sperrzone",
        "sperrfläche",
        "sperrflaeche",
        "sperrbereich",  # de
        "interdit",
        "zone interdite",  # fr
    ),
    Role.OBSTACLE: (
        "obstacle",
        "fence",
        "wall",
        "building",
        "tree",
        "pole",
        "hindernis",
        "zaun",
        "mauer",
        "gebäude",  # de
    ),
}

KNOWN_ROLES = "dig, dump, neutral (temp dump), nodump, nogo, obstacle (fence)"

_LETTER = r"[^\W\d_]"  # a letter of any script: words end where letters end, so 'dig1' is 'dig'
_PHRASES = sorted(((p, r) for r, ps in SPELLINGS.items() for p in ps), key=lambda pr: -len(pr[0]))


def _phrase_pattern(i: int, phrase: str) -> str:
    words = r"\s+".join(re.escape(w) for w in phrase.split())
    return f"(?<!{_LETTER})(?P<r{i}>{words})(?!{_LETTER})"


_ROLE_RE = re.compile("|".join(_phrase_pattern(i, p) for i, (p, _) in enumerate(_PHRASES)))


def normalise(text: str) -> str:
    return " ".join(re.sub(r"[-_./]+", " ", text.casefold()).split())


def find_role(text: str | None) -> Role | None:
    """The role named in ``text`` (first role word wins), or None."""
    found = role_in_name(text)
    return found.role if found is not None else None


@dataclass(frozen=True)
class NamedRole:
    """A role word found in a name: ``leading`` when the name is, or starts with, the
    role (``dig``, ``dig depth=1``, ``no-go: gas main``, ``1. Aushub``), not when the
    word only appears inside free text (``Weg entlang Zaun``)."""

    role: Role
    word: str
    leading: bool


def role_in_name(text: str | None) -> NamedRole | None:
    """The first role word of ``text`` and whether it leads the name, or None."""
    if not text:
        return None
    norm = normalise(strip_targets(text))
    m = _ROLE_RE.search(norm)
    if m is None:
        return None
    # Leading: nothing but numbering and punctuation before it ("1. Aushub", "- dig").
    leading = re.search(_LETTER, norm[: m.start()]) is None
    return NamedRole(_PHRASES[int(m.lastgroup[1:])][1], m.group(0), leading)  # type: ignore[index]


# -- targets written in names or descriptions ---------------------------------------
_NUMBER = r"[+-]?\d+(?:[.,]\d+)?"
_TARGET_RE = re.compile(
    rf"(?<!{_LETTER})(?P<key>depth|tiefe|elevation|elev|höhe|hoehe|kote)\s*(?:=|:)\s*(?P<val>{_NUMBER})\s*(?P<unit>mm|cm|m|ft|feet|in)?(?!{_LETTER})",
    re.IGNORECASE,
)
_KEYS = {"depth": "depth", "tiefe": "depth", "elevation": "elevation", "elev": "elevation", "höhe": "elevation", "hoehe": "elevation", "kote": "elevation"}
_UNITS = {None: 1.0, "m": 1.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class WrittenTarget:
    """A target as written: ``kind`` 'depth' (m below today's ground) or 'elevation' (m, datum decided later)."""

    kind: str
    value: float


def strip_targets(text: str) -> str:
    return _TARGET_RE.sub(" ", text)


def parse_target(text: str | None) -> WrittenTarget | None:
    """``depth=1.2``, ``Depth = 1.2 m``, ``elevation: 437,5`` ... -> WrittenTarget; ValueError if contradictory."""
    if not text:
        return None
    found = []
    for m in _TARGET_RE.finditer(text):
        unit = (m.group("unit") or "").lower() or None
        if unit not in _UNITS:
            raise ValueError(f"'{m.group(0).strip()}': give targets in metres")
        value = float(m.group("val").replace(",", ".")) * _UNITS[unit]
        found.append(WrittenTarget(_KEYS[m.group("key").lower()], value))
    if not found:
        return None
    if len(set(found)) > 1:
        raise ValueError("more than one target (" + ", ".join(f"{t.kind}={t.value:g}" for t in found) + ")")
    return make_target(found[0].kind, found[0].value)


def make_target(kind: str, value: float) -> WrittenTarget:
    """A checked target: finite, and a depth > 0."""
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{kind} must be a finite number of metres")
    if kind == "depth" and not value > 0:
        raise ValueError(f"depth must be > 0 m, got {value:g}")
    return WrittenTarget(kind, value)
