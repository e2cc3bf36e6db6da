"""The G-code subset of the CNC emulator (docs/cnc.md), read with gcodeparser.

gcodeparser (a maintained parser on PyPI) splits each line into commands (a G or M word
and the words that follow it).  It is lenient: a word before the first G or M of a line
("S1322 M3"), a character it does not know, or a second dot ("X1.2.3") is silently
dropped or turned into text.  A part programme must never lose a word, so a strict
lexical pass reads every line first: comments are removed (";" to the end of the line,
"( ... )"), a leading line number N... and a "%" line are skipped, and what is left must
be words (a letter and a number).  Those words, written in a form gcodeparser reads
("X10." as "X10.0"), go to gcodeparser; what it returns must hold exactly the words the
lexical pass found, or the line is refused naming the word it would have lost.

Then the subset's rules: each line has one action (G0, G1, G4, G178, M3, M5, M2/M30) and
may carry G21, G90, G91, which take effect before it; each command takes only its own
words; F (feed, mm/min) and S (spindle, rpm) are modal.  Everything outside is refused
with a ProgrammeError naming the file, the line and the word.  Nothing here knows the
machine: positions are resolved and checked against the limits by plan.py.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import gcodeparser

from .errors import ProgrammeError

# The action commands and the words each takes.
WORDS: dict[str, str] = {
    "G0": "XYZF",
    "G1": "XYZF",
    "G4": "P",
    "G178": "UVZILQXPFDR",
    "M3": "S",
    "M5": "",
    "M2": "",
    "M30": "",
}
MODAL = ("G21", "G90", "G91")   # on a line of their own or beside one action

# Known codes refused with a reason of their own (the rest: "not in the subset").
REFUSED: dict[str, str] = {
    "G2": "arcs are not in the subset (G0/G1 only)",
    "G3": "arcs are not in the subset (G0/G1 only)",
    "G20": "inch units are not supported: the programme is in mm (G21)",
    "M4": "refused: the wheel turns one way (M3 only)",
    "T": "no tool change on a surface grinder",
}

_WORD = re.compile(r"([A-Za-z])[ \t]*([-+]?(?:\d+\.?\d*|\.\d+))?")
_LINENO = re.compile(r"^[ \t]*[Nn]\d+")
_INT_WORDS = {("G178", "L"), ("G178", "P"), ("G178", "D")}


@dataclass(frozen=True)
class Command:
    """One action of the programme with the modal state in force for it."""
    line: int                       # 1-based line in the file
    code: str                       # "G0", "G1", "G4", "G178", "M3", "M5", "M30" (M2 too)
    words: dict[str, float]         # the command's words (letter -> value), as written
    absolute: bool                  # G90 (True) or G91 in force
    feed_mm_per_min: float | None   # modal F after this line's words
    rpm: float | None               # modal S after this line's words
    text: str = field(default="", compare=False)   # the source line (for messages)


def _strip_comments(raw: str, source: str, lineno: int) -> str:
    out, i, n = [], 0, len(raw)
    while i < n:
        c = raw[i]
        if c == ";":
            break
        if c == "(":
            j = raw.find(")", i + 1)
            k = raw.find("(", i + 1)
            if j < 0:
                raise ProgrammeError(source, lineno, "(", "comment not closed on its line")
            if 0 <= k < j:
                raise ProgrammeError(source, lineno, "(", "nested comments are not supported")
            out.append(" ")
            i = j + 1
            continue
        if c == ")":
            raise ProgrammeError(source, lineno, ")", "no comment to close")
        out.append(c)
        i += 1
    return "".join(out)


def _lex(text: str, source: str, lineno: int) -> list[tuple[str, str | None]]:
    """The words of a comment-free line: (upper-case letter, number text or None)."""
    words, i = [], 0
    while True:
        while i < len(text) and text[i] in " \t\r\n":
            i += 1
        if i >= len(text):
            return words
        m = _WORD.match(text, i)
        if not m:
            bad = text[i:].split()[0]
            raise ProgrammeError(source, lineno, bad,
                                 f"not a G-code word (a letter and a number): {text.strip()!r}")
        words.append((m.group(1).upper(), m.group(2)))
        i = m.end()


def _canon(num: str) -> str:
    """A number as gcodeparser reads it: '10.' -> '10.0', '.5' -> '0.5', '-.5' -> '-0.5'."""
    sign = num[0] if num[0] in "+-" else ""
    body = num[len(sign):]
    if body.endswith("."):
        body += "0"
    if body.startswith("."):
        body = "0" + body
    return ("-" if sign == "-" else "") + body


def read(path: str | Path) -> list[Command]:
    """The commands of the programme file at path (ProgrammeError if outside the subset)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ProgrammeError(str(p), 0, "", f"cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ProgrammeError(str(p), 0, "", "not a text file") from None
    return parse(text, str(p))


def parse(text: str, source: str = "<programme>") -> list[Command]:
    """The commands of a programme text; source names it in errors."""
    lines = text.splitlines()
    lexed: dict[int, list[tuple[str, str | None]]] = {}
    canon = []
    for i, raw in enumerate(lines):
        lineno = i + 1
        body = _strip_comments(raw, source, lineno)
        if body.strip() == "%":
            body = ""
        if body.lstrip().startswith("/"):
            raise ProgrammeError(source, lineno, "/", "block delete is not in the subset")
        body = _LINENO.sub(" ", body, count=1)
        words = _lex(body, source, lineno)
        for letter, num in words:
            if num is None:
                raise ProgrammeError(source, lineno, letter, "a word needs a number")
        lexed[lineno] = words
        canon.append(" ".join(f"{ltr}{_canon(num)}" for ltr, num in words))
    # gcodeparser reads the canonical text (one line per source line: line_index = i)
    parsed: dict[int, list[gcodeparser.GcodeLine]] = {}
    for gl in gcodeparser.parse_gcode_lines("\n".join(canon) + "\n"):
        parsed.setdefault(gl.line_index + 1, []).append(gl)

    commands: list[Command] = []
    absolute, feed, rpm = True, None, None
    ended = False
    for lineno, words in lexed.items():
        if not words:
            continue
        src = lines[lineno - 1].strip()
        got = parsed.get(lineno, [])
        _check_complete(words, got, source, lineno)
        actions, modal = [], []
        for gl in got:
            if gl.command[0] == "T":
                raise ProgrammeError(source, lineno, gl.command_str, REFUSED["T"])
            code = f"{gl.command[0]}{gl.command[1]}"
            if code in REFUSED:
                raise ProgrammeError(source, lineno, code, REFUSED[code])
            if code in MODAL:
                if gl.params:
                    w = next(iter(gl.params))
                    raise ProgrammeError(source, lineno, f"{w}{_fmt(gl.params[w])}",
                                         f"{code} takes no words (a motion needs its G0/G1 "
                                         f"on the line: no modal motion)")
                modal.append(code)
            elif code in WORDS:
                actions.append((code, gl))
            else:
                raise ProgrammeError(source, lineno, code,
                                     "not in the subset (docs/cnc.md: G0 G1 G4 G21 G90 G91 "
                                     "G178 M2 M3 M5 M30)")
        if len(actions) > 1:
            raise ProgrammeError(source, lineno, actions[1][0],
                                 f"one action per line ({actions[0][0]} is already on it)")
        for code in modal:
            if code == "G90":
                absolute = True
            elif code == "G91":
                absolute = False
        if not actions:
            continue
        code, gl = actions[0]
        vals: dict[str, float] = {}
        for w, v in gl.params.items():
            if w not in WORDS[code]:
                allowed = " ".join(WORDS[code]) or "none"
                raise ProgrammeError(source, lineno, f"{w}{_fmt(v)}",
                                     f"not a word of {code} (its words: {allowed})")
            vals[w] = float(v)
        _check_values(code, vals, source, lineno)
        if "F" in vals:
            feed = vals["F"]
        if code == "M3":
            if "S" in vals:
                rpm = vals["S"]
            elif rpm is None:
                raise ProgrammeError(source, lineno, "M3", "no spindle speed: write M3 S<rpm>")
        if code == "G1" and feed is None:
            raise ProgrammeError(source, lineno, "G1", "no feed: write F<mm/min> (modal)")
        if code == "G178" and feed is None:
            raise ProgrammeError(source, lineno, "G178", "no table feed: write F<mm/min>")
        code = "M30" if code == "M2" else code
        commands.append(Command(lineno, code, vals, absolute, feed, rpm, src))
        if code == "M30":
            ended = True
            break     # the programme ends here; what follows is not read
    if not ended:
        raise ProgrammeError(source, len(lines), "", "no M30 or M2: a programme must end "
                             "with one (a truncated file is refused)")
    return commands


def _fmt(v) -> str:
    if isinstance(v, bool):
        return ""
    return f"{v:g}" if isinstance(v, float) else str(v)


def _check_complete(words, got, source: str, lineno: int) -> None:
    """Every word the lexical pass found is in what gcodeparser returned, once, and
    nothing else is."""
    letters: set[str] = set()
    for ltr, num in words:             # a letter twice in one command (gcodeparser keeps one)
        if ltr in "GMT":
            letters = set()
        elif ltr in letters:
            raise ProgrammeError(source, lineno, f"{ltr}{num}", "given twice in one command")
        else:
            letters.add(ltr)
    theirs = []
    for gl in got:
        theirs.append((gl.command[0], float(gl.command[1])))
        for w, v in gl.params.items():
            if isinstance(v, (bool, str)):
                raise ProgrammeError(source, lineno, f"{w}{v if isinstance(v, str) else ''}",
                                     "not a number")
            theirs.append((w, float(v)))
    first_cmd = next((k for k, (ltr, _) in enumerate(words) if ltr in "GMT"), None)
    rest = list(theirs)
    for idx, (ltr, num) in enumerate(words):
        key = (ltr, float(num))
        if key in rest:
            rest.remove(key)
            continue
        if ltr in "GMT" and not re.fullmatch(r"[-+]?\d+", num):
            raise ProgrammeError(source, lineno, f"{ltr}{num}", f"{ltr} codes are whole numbers")
        if first_cmd is None or idx < first_cmd:
            raise ProgrammeError(source, lineno, f"{ltr}{num}",
                                 "a word before the line's G or M command is not read: "
                                 "write it after the command (e.g. M3 S1322, G1 X5 F300)")
        raise ProgrammeError(source, lineno, f"{ltr}{num}", "not read by the parser")
    if rest:
        ltr, v = rest[0]
        raise ProgrammeError(source, lineno, f"{ltr}{v:g}",
                             "the parser read a word that is not on the line")


def _check_values(code: str, w: dict[str, float], source: str, lineno: int) -> None:
    def bad(letter: str, why: str):
        raise ProgrammeError(source, lineno, f"{letter}{w[letter]:g}", why)

    for letter, v in w.items():
        if not math.isfinite(v):
            bad(letter, "not a finite number")
        if (code, letter) in _INT_WORDS and v != int(v):
            bad(letter, "must be a whole number")
    if "F" in w and w["F"] <= 0:
        bad("F", "the feed must be > 0 mm/min")
    if code == "M3" and "S" in w and w["S"] <= 0:
        bad("S", "the spindle speed must be > 0 rpm (stop it with M5)")
    if code == "G4":
        if "P" not in w:
            raise ProgrammeError(source, lineno, "G4", "no dwell time: write G4 P<seconds>")
        if w["P"] < 0:
            bad("P", "the dwell must be >= 0 s")
    if code == "G178":
        for need in "UVZ":
            if need not in w:
                raise ProgrammeError(source, lineno, "G178",
                                     f"{need} is required (U stroke start Y, V stroke end Y, "
                                     f"Z final depth)")
        if w["U"] == w["V"]:
            bad("V", "the stroke's end must differ from its start U")
        if "I" not in w and "L" not in w:
            raise ProgrammeError(source, lineno, "G178",
                                 "give the infeed per pass I or the number of passes L")
        if "I" in w and w["I"] <= 0:
            bad("I", "the infeed per pass must be > 0 mm")
        if "L" in w and w["L"] < 1:
            bad("L", "the number of passes must be >= 1")
        if "P" in w and w["P"] < 0:
            bad("P", "the spark-out passes must be >= 0")
        if "Q" in w and w["Q"] < 0:
            bad("Q", "the cross-feed is a step size >= 0 mm (its direction is toward X)")
        if w.get("Q", 0) > 0 and "X" not in w:
            raise ProgrammeError(source, lineno, "G178",
                                 "a cross-feed Q needs X, the X where each level's cross-feed ends")
        if "D" in w and w["D"] not in (0, 1):
            bad("D", "0 (reciprocating) or 1 (one-way)")
        if "R" in w and w["R"] <= 0:
            bad("R", "the lift clearance must be > 0 mm")
        if w.get("D", 0) == 1 and "R" not in w:
            raise ProgrammeError(source, lineno, "G178",
                                 "one-way (D1) returns with the wheel lifted: give the clearance R")
