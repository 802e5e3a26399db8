"""Command-line overrides of a study, Hydra-like: `grid.damping=1,5,20 fixed.duration_s=10 sample.n=512`.

    section.key=value     set a value; section is fixed, grid, sample, sample.ranges, output, tune,
                          tune.params, tune.params.<name>, tune.target, tune.batch or tune.batch.ranges
                          (the steady objective's conditions), or none for the top-level keys (name,
                          description, precision, figures)
    grid.key=a,b,c        a comma list is the list of grid values (or write it as TOML: [a, b, c])
    ~section.key          remove a key (e.g. ~grid.wind_speed to fall back to the model default)

A value is read as a TOML value (numbers, true/false, "strings", [lists], { tables }); anything that is
not valid TOML is taken as a bare string (`fixed.drag_model=quadratic`). Moving a parameter between
[fixed], [grid] and [sample.ranges] is allowed: setting it in one removes it from the others. The result
is validated exactly like a study file.
"""
from __future__ import annotations

import copy
import re
import tomllib

from ..errors import InputError, shown_value

PARAM_SECTIONS = ("fixed", "grid", "sample.ranges")
SHOWN_CHARS = 120  # an override echoed in an error is cut to this length
SECTIONS = ("fixed", "grid", "sample", "sample.ranges", "output", "tune", "tune.params", "tune.params.<name>",
            "tune.target", "tune.batch", "tune.batch.ranges")


def _known_section(section: str) -> bool:
    """One of SECTIONS; tune.params.<name> sets one field of a tuned parameter (tune.params.damping.init=10)."""
    if section in SECTIONS:
        return True
    head, _, name = section.rpartition(".")
    return head == "tune.params" and bool(name)


MAX_KEY_PARTS = 16  # as deep as a study's tables and arrays may nest (sweep/input/study.py)
# what a key's parts look like in TOML text once its strings and comments are blanked: a TOML parser keeps every
# prefix of a dotted key, so a key of n parts costs it time and memory of order n^2 (80,000 parts: ~24 GB)
_TOML_STRINGS = re.compile(r'"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'', re.S)
_TOML_COMMENT = re.compile(r"#[^\n]*")
# starting only where a run of key characters starts, each part taken whole: linear in the text's length
_DOTTED = re.compile(r"(?<![A-Za-z0-9_-])[A-Za-z0-9_-]++(?:[ \t]*+\.[ \t]*+[A-Za-z0-9_-]++){%d,}" % MAX_KEY_PARTS)


def check_key_parts(text: str, src: str) -> None:
    """Refuse, before a TOML parser sees it, a dotted key of more than MAX_KEY_PARTS parts (deeper than any table
    a study may nest)."""
    if text.count(".") <= MAX_KEY_PARTS:
        return
    blank = _TOML_COMMENT.sub("", _TOML_STRINGS.sub("s", text))
    m = _DOTTED.search(blank)
    if m:
        parts = m.group().count(".") + 1
        raise InputError(f"{src}: a dotted key of {parts:,} parts ({shown_value(m.group())}); a key has at most "
                         f"{MAX_KEY_PARTS} parts (tables are nested at most {MAX_KEY_PARTS} deep)")


def shown(text: str) -> str:
    """An override as an error echoes it: repr, cut to a readable length."""
    r = repr(text)
    return r if len(r) <= SHOWN_CHARS else f"{r[:SHOWN_CHARS]}... ({len(text):,} characters)"


def _value(text: str, as_list: bool, o: str):
    def one(t: str):
        t = t.strip()
        check_key_parts(t, f"override {shown(o)}")
        try:
            parsed = tomllib.loads(f"v = {t}")
        except (tomllib.TOMLDecodeError, RecursionError):
            return t
        except ValueError as e:  # an integer of more digits than Python converts (4,300)
            raise InputError(f"override {shown(o)}: its value cannot be read ({str(e)[:80]})") from None
        if list(parsed) != ["v"]:  # `0.3\n[evil]\nx=1`: more than one value
            raise InputError(f"override {shown(o)}: its value holds more than one TOML value "
                             f"({sorted(parsed)[:5]}); give one value per override")
        return parsed["v"]
    if "\n" in text or "\r" in text:
        raise InputError(f"override {shown(o)}: its value spans several lines; an override is one line "
                         f"(write a newline inside a string as \\n)")
    if as_list and not text.strip().startswith("["):
        return [one(t) for t in _split(text)]
    return one(text)


def _split(text: str) -> list[str]:
    """Split on commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        cur += ch
    return parts + [cur]


def apply_overrides(raw: dict, overrides) -> dict:
    """A new study dict with the overrides applied (raw is not changed)."""
    if overrides is None:
        return raw
    if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides):
        raise InputError(f"overrides = {shown(str(overrides))} must be a list of strings such as "
                         f"'grid.zeta=0.1,0.2'")
    out = copy.deepcopy(raw)
    for o in overrides:
        remove = o.startswith("~")
        path, eq, value = (o[1:] if remove else o).partition("=")
        if not remove and not eq:
            raise InputError(f"override {shown(o)} must be section.key=value (e.g. grid.zeta=0.1,0.2 or "
                             f"fixed.duration_s=10) or ~section.key")
        section, _, key = path.strip().rpartition(".")
        if not key or (section and not _known_section(section)):
            raise InputError(f"override {shown(o)}: {shown(path.strip())} must be a top-level key or one of "
                             f"{[s + '.<key>' for s in SECTIONS]}")
        table = out
        for part in section.split(".") if section else []:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise InputError(f"override {shown(o)}: [{section}] is not a table in the study")
        if remove:
            if key not in table:
                raise InputError(f"override {shown(o)}: the study has no {shown(path.strip())} to remove")
            del table[key]
            continue
        if section in PARAM_SECTIONS:
            for other in PARAM_SECTIONS:
                if other != section:
                    t = out
                    for part in other.split("."):
                        t = t.get(part, {}) if isinstance(t, dict) else {}
                    if isinstance(t, dict):
                        t.pop(key, None)
        table[key] = _value(value, section == "grid", o)
    return out
