"""Reading one MEASURED input of ./grind gap into a validated Dataset (docs/gapdata.md).

Three kinds of input, one result:

  measured  a dataset folder: measured.csv (t_s, y_mm, fn_N, ft_N, pass) and meta.json
            (operating point, passes, wheel, workpiece, nominal model, sampling chain,
            columns), as the measured datasets of docs/gapdata.md;
  lcmlog    the LCM log of a ./grind cosim run (DIR/cosim.lcmlog, or the file itself); the
            run folder's summary.json gives the resolved configuration;
  simrun    a ./grind sim run folder (forces.csv + summary.json).

For the last two a meta in the measured schema is derived from the run's configuration
(operating point, passes, wheel, workpiece, nominal model, sampling = the record rate, no
anti-alias filter, no amplifier) and the force is put in the dataset's frame and signs:

  fn_N = fz_N              the normal force on the workpiece, > 0 pressing it down: the
                           library's fz_N is the force of the workpiece on the wheel in the
                           machine frame (Z up), which is the wheel's push on the workpiece
                           with the sign of "down" (Newton's third law);
  ft_N = -spin * fy_N      > 0 along the wheel's cutting velocity: fy_N is the workpiece's
                           force on the wheel along Y, the wheel drags the workpiece along
                           its surface speed, whose direction at the lowest point is
                           wheel.spin * (+Y);
  y_mm                     the wheel centre from the pass's entry edge (the commanded Y of
                           the lowest point for a +Y stroke, length - Y for a -Y stroke), so
                           that y rises through every pass as in a measured record.

Both kinds read the filtered output (the record's fy_N / fz_N, the log's out[] array),
so a co-simulation folder read as its log or as its forces.csv gives the same forces.

Every problem is a DatasetError whose message names the file, the pass (and line) and
what is wrong; nothing is guessed or repaired here (chain.clean removes the offsets,
drift and spikes of a valid record).
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS = ("t_s", "y_mm", "fn_N", "ft_N", "pass")
COLUMN_UNITS = {"t_s": "s", "y_mm": "mm", "fn_N": "N", "ft_N": "N"}
COLUMN_TEXT = {
    "t_s": "time, s (campaign clock; gaps between passes are the return strokes)",
    "y_mm": "table position of the wheel centre relative to the workpiece, mm (0 = leading "
            "edge where the wheel enters, {L:g} = trailing edge)",
    "fn_N": "normal force on the workpiece, N (> 0 pressing it down)",
    "ft_N": "tangential force, N (> 0 along the wheel cutting velocity)",
    "pass": "pass index, 1-based",
}
# Units a column or key may name: anything else in that place is "unknown units".
KNOWN_UNITS = {"s", "ms", "us", "µs", "min", "mm", "m", "um", "µm", "nm", "in", "N", "kN",
               "mN", "lbf", "Hz", "kHz"}

# A record of a pass needs at least this much air before and after the contact (the
# amplifier's offset and drift are estimated from it).
MIN_AIR_S = 0.05
MIN_AIR_SAMPLES = 16
# The air boundary's margin beyond the deepest possible chord: a fixed part plus the
# anti-alias filter's half length and a few samples of travel (docs/gapdata.md).
AIR_MARGIN_MM = 1.0
AIR_MARGIN_SAMPLES = 3
# ./grind cosim's log holds every step (the daemons write it themselves, docs/cosim.md); a
# log recorded otherwise (lcm-logger on the group drops datagrams under load) or edited may
# not: a pass missing at most this fraction of its steps, in runs no longer than
# LOG_LOST_RUN, has them filled in by linear interpolation (and says so in the meta's
# sampling.sensor); more is refused.
LOG_LOST_FRACTION = 0.05
LOG_LOST_RUN = 100
# A pass has contact when the median force over the contact span exceeds the air level
# by this many noise standard deviations.
CONTACT_SIGMAS = 3.0


class DatasetError(ValueError):
    """A MEASURED input that cannot be used; the message names the file, the pass (and
    line) and what is wrong.  The parts are kept as attributes too."""

    def __init__(self, file: Path | str, what: str, pass_index: int | None = None,
                 line: int | None = None, line_word: str = "line"):
        self.file, self.what, self.pass_index, self.line = Path(file), what, pass_index, line
        where = str(file)
        if line is not None:
            where += f": {line_word} {line}"   # an LCM log's rows are its steps
            if pass_index is not None:
                where += f" (pass {pass_index})"
        elif pass_index is not None:
            where += f": pass {pass_index}"
        super().__init__(f"{where}: {what}")


@dataclass
class PassRecord:
    index: int                 # 1-based, as in the file
    t_s: np.ndarray            # raw samples: campaign clock, s
    y_mm: np.ndarray           # wheel centre from the entry edge, mm
    fn_N: np.ndarray           # normal force on the workpiece, N (> 0 pressing down)
    ft_N: np.ndarray           # tangential force, N (> 0 along the cutting velocity)
    z_mm: float                # commanded Z of the pass relative to the initial surface (-k*infeed)


@dataclass
class Dataset:
    path: Path
    name: str
    kind: str                  # "measured" | "lcmlog" | "simrun"
    meta: dict                 # meta.json (or one derived from the log/run in the same schema)
    rate_hz: float
    passes: list[PassRecord]


# ---- files -------------------------------------------------------------------------------

def _text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(path, "no such file") from None
    except OSError as e:
        raise DatasetError(path, f"cannot read: {e.strerror}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise DatasetError(path, f"not UTF-8 text: byte 0x{raw[e.start]:02x} at byte offset "
                           f"{e.start}", line=line) from None


def _reject_constant(name: str):
    raise ValueError(f"{name} is not JSON (write null, or a number)")


def read_json(path: Path) -> dict:
    """A JSON object from path; DatasetError for a non-UTF-8 file, malformed JSON (with
    the line and column), NaN/Infinity literals, or a top level that is not an object."""
    text = _text(path)
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise DatasetError(path, f"malformed JSON: {e.msg} (column {e.colno})",
                           line=e.lineno) from None
    except ValueError as e:
        raise DatasetError(path, f"malformed JSON: {e}") from None
    if not isinstance(obj, dict):
        raise DatasetError(path, "malformed JSON: the top level must be an object {...}")
    return obj


def _split_unit(name: str) -> tuple[str, str]:
    stem, sep, unit = name.rpartition("_")
    return (stem, unit) if sep else (name, "")


def read_csv(path: Path, need: list[str], units: dict[str, str] | None = None,
             pass_col: str | None = "pass", pass_offset: int = 0
             ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The columns need of a CSV file with a header line, as float arrays, and each row's
    line number in the file.  Extra columns are ignored.  DatasetError (naming the line and,
    where it can be read, the row's pass: pass_col + pass_offset) for a missing column, a
    column with another unit than units[name], a row with the wrong number of fields, a
    value that is not a number, NaN or infinity."""
    text = _text(path)
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise DatasetError(path, "empty file (a header line and rows expected)")
    header = [h.strip() for h in lines[0].rstrip("\r").split(",")]
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise DatasetError(path, f"column {dup[0]!r} appears more than once in the header", line=1)
    for name in need:
        if name in header:
            continue
        stem, unit = _split_unit(name)
        other = [h for h in header if _split_unit(h)[0] == stem and _split_unit(h)[1] != unit]
        if other and units and name in units:
            got = _split_unit(other[0])[1]
            kind = "unknown units" if got not in KNOWN_UNITS else "units not the format's"
            raise DatasetError(path, f"column {other[0]!r}: {kind} {got!r} (the format has "
                               f"{name!r}, in {units[name]})", line=1)
        raise DatasetError(path, "missing column " + repr(name) + " (the header has: "
                           + ", ".join(header) + "; the format needs: " + ", ".join(need) + ")",
                           line=1)
    idx = [header.index(n) for n in need]
    body = [ln.rstrip("\r") for ln in lines[1:]]
    if not body:
        raise DatasetError(path, "no data rows after the header")
    table = None
    if all(body):
        try:
            table = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", comments=None,
                               ndmin=2, dtype=np.float64)
        except ValueError:
            table = None
        if table is not None and table.shape[1] != len(header):
            table = None
    if table is None:
        _scan_rows(path, body, header, need, pass_col, pass_offset)   # raises
        raise DatasetError(path, "cannot be read as numbers")       # pragma: no cover
    cols = {n: table[:, i] for n, i in zip(need, idx)}
    lineno = np.arange(2, 2 + len(body))
    pass_of = (lambda r: _int_or_none(cols[pass_col][r], pass_offset)) if pass_col in cols else (lambda r: None)
    for n in need:
        bad = np.flatnonzero(~np.isfinite(cols[n]))
        if len(bad):
            r = int(bad[0])
            what = "NaN" if math.isnan(cols[n][r]) else "infinite"
            raise DatasetError(path, f"{n} is {what} (every value must be a finite number)",
                               pass_of(r), int(lineno[r]))
    return cols, lineno


def _int_or_none(v: float, offset: int) -> int | None:
    return int(v) + offset if math.isfinite(v) and v == int(v) else None


def _scan_rows(path: Path, body: list[str], header: list[str], need: list[str],
               pass_col: str | None, pass_offset: int) -> None:
    """The slow way through rows that np.loadtxt refused: the first bad one, named."""
    pi = header.index(pass_col) if pass_col in header else None
    for i, ln in enumerate(body):
        line = i + 2
        if not ln.strip():
            raise DatasetError(path, "empty line inside the data", line=line)
        fields = ln.split(",")
        p = None
        if pi is not None and pi < len(fields):
            try:
                p = _int_or_none(float(fields[pi]), pass_offset)
            except ValueError:
                p = None
        if len(fields) != len(header):
            raise DatasetError(path, f"{len(fields)} fields, the header has {len(header)}", p, line)
        for j, f in enumerate(fields):
            try:
                float(f)
            except ValueError:
                raise DatasetError(path, f"{header[j]} = {f.strip()!r} is not a number", p,
                                   line) from None


# ---- meta.json ------------------------------------------------------------------------------

# section -> key -> rule: "pos" > 0, "nonneg" >= 0, "int" integer >= 1, "frac" in [0, 1),
# "str", "range" [lo, hi] with lo < hi; a trailing "?" allows null.
META_SCHEMA: dict[str, dict[str, str]] = {
    "operating_point": {"infeed_mm": "pos", "table_speed_m_per_min": "pos", "wheel_rpm": "pos"},
    "passes": {"n_passes": "int", "return_stroke_s": "nonneg?"},
    "wheel": {"diameter_mm": "pos", "width_mm": "pos"},
    "workpiece": {"length_y_mm": "pos", "y_range_mm": "range"},
    "nominal_model": {"K_J_per_mm3": "pos", "n": "frac", "mu_Fn_over_Ft": "pos",
                      "contact_stiffness_N_per_um": "pos?",
                      "machine_static_stiffness_N_per_um": "pos?"},
    "sampling": {"rate_Hz": "pos", "daq_rate_Hz": "pos", "decimation": "int",
                 "anti_alias": "str", "air_before_after_pass_s": "nonneg?"},
    "columns": {c: "str" for c in COLUMNS},
}
_RULE_TEXT = {"pos": "a number > 0", "nonneg": "a number >= 0", "int": "an integer >= 1",
              "frac": "a number >= 0 and < 1", "str": "a text",
              "range": "[lo, hi] with lo < hi (numbers)"}


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _rule_ok(rule: str, v: Any) -> bool:
    if rule == "pos":
        return _is_num(v) and v > 0
    if rule == "nonneg":
        return _is_num(v) and v >= 0
    if rule == "int":
        return _is_num(v) and v == int(v) and v >= 1
    if rule == "frac":
        return _is_num(v) and 0 <= v < 1
    if rule == "str":
        return isinstance(v, str) and bool(v.strip())
    if rule == "range":
        return (isinstance(v, list) and len(v) == 2 and all(_is_num(x) for x in v)
                and v[0] < v[1])
    raise AssertionError(rule)


def check_meta(meta: dict, path: Path) -> None:
    """Every key of META_SCHEMA present with a valid value, the units the keys name known
    and the format's, the sampling chain consistent (rate x decimation = DAQ rate, the
    anti-alias text parseable), the y range as long as the workpiece.  Keys beyond the
    schema are allowed (and kept)."""
    from . import chain
    for section, keys in META_SCHEMA.items():
        sec = meta.get(section)
        if not isinstance(sec, dict):
            what = "missing" if sec is None else "not an object {...}"
            raise DatasetError(path, f"section {section!r} {what} (the format's sections: "
                               + ", ".join(META_SCHEMA) + ")")
        for key, rule in keys.items():
            name = f"{section}.{key}"
            if key not in sec:
                first = key.split("_")[0]
                other = [k for k in sec if k not in keys and k.split("_")[0] == first]
                if other:
                    got = other[0][len(first) + 1:] if "_" in other[0] else ""
                    raise DatasetError(path, f"{section}.{other[0]}: unknown units "
                                       f"{got!r} (the format has {name})")
                raise DatasetError(path, f"missing key {name} ({_RULE_TEXT[rule.rstrip('?')]})")
            v = sec[key]
            if rule.endswith("?") and v is None:
                continue
            if not _rule_ok(rule.rstrip("?"), v):
                raise DatasetError(path, f"{name} = {json.dumps(v)}: expected "
                                   f"{_RULE_TEXT[rule.rstrip('?')]}"
                                   + (" or null" if rule.endswith("?") else ""))
    cols = meta["columns"]
    for col, unit in COLUMN_UNITS.items():
        m = re.match(r"^[^,(]*,\s*([^\s,(;]+)", cols[col])
        if m and m.group(1) != unit:
            got = m.group(1)
            kind = "unknown units" if got not in KNOWN_UNITS else "units not the format's"
            raise DatasetError(path, f"columns.{col} = {cols[col]!r}: {kind} {got!r} (the "
                               f"column {col} is in {unit})")
    s = meta["sampling"]
    if abs(s["rate_Hz"] * s["decimation"] - s["daq_rate_Hz"]) > 1e-6 * s["daq_rate_Hz"]:
        raise DatasetError(path, f"sampling.rate_Hz = {s['rate_Hz']:g} x sampling.decimation "
                           f"= {s['decimation']:g} is not sampling.daq_rate_Hz = "
                           f"{s['daq_rate_Hz']:g}")
    try:
        chain.parse_anti_alias(s["anti_alias"], s["daq_rate_Hz"])
    except ValueError as e:
        raise DatasetError(path, f"sampling.anti_alias: {e}") from None
    wp = meta["workpiece"]
    lo, hi = wp["y_range_mm"]
    if abs((hi - lo) - wp["length_y_mm"]) > 1e-6 * wp["length_y_mm"]:
        raise DatasetError(path, f"workpiece.y_range_mm = [{lo:g}, {hi:g}] spans {hi - lo:g} "
                           f"mm but workpiece.length_y_mm = {wp['length_y_mm']:g}")


# ---- geometry: where the wheel touches -----------------------------------------------------

def half_chord_mm(diameter_mm: float, depth_mm: float) -> float:
    """Half the chord of a wheel of that diameter cut to depth_mm below a flat surface."""
    R = diameter_mm / 2
    d = min(max(depth_mm, 0.0), R)
    return math.sqrt(d * (2 * R - d))


@dataclass
class Span:
    """Along y (the dataset frame) for one pass: the wheel touches the workpiece at the
    nominal depth of cut for contact_mm[0] < y < contact_mm[1]; it is certainly clear of
    it (deepest possible chord plus the margin) for y < air_mm[0] or y > air_mm[1]."""
    contact_mm: tuple[float, float]
    air_mm: tuple[float, float]
    half_chord_mm: float
    margin_mm: float


def span(meta: dict, pass_index: int) -> Span:
    """The contact and air spans of pass pass_index (1-based).  The nominal depth of cut of
    every pass is the infeed (pass k grinds the surface pass k-1 left); the air boundary
    takes the deepest chord the pass could have, its whole commanded depth k x infeed below
    the initial surface plus 5 um (a surface risen by heat or left high by deflection
    cannot reach further), plus AIR_MARGIN_MM and the travel during the anti-alias filter's
    half length and AIR_MARGIN_SAMPLES samples."""
    from . import chain
    D = meta["wheel"]["diameter_mm"]
    a = meta["operating_point"]["infeed_mm"]
    v = meta["operating_point"]["table_speed_m_per_min"] * 1000 / 60      # mm/s
    y0, y1 = meta["workpiece"]["y_range_mm"]
    s = meta["sampling"]
    fir = chain.parse_anti_alias(s["anti_alias"], s["daq_rate_Hz"])
    half_fir_s = 0.0 if fir is None else (fir.taps - 1) / 2 / s["daq_rate_Hz"]
    depth = _pass_depth_mm(meta, pass_index)
    hc = half_chord_mm(D, a)
    hc_max = half_chord_mm(D, max(depth, a) + 0.005)
    margin = AIR_MARGIN_MM + v * (half_fir_s + AIR_MARGIN_SAMPLES / s["rate_Hz"])
    return Span((y0 - hc, y1 + hc), (y0 - hc_max - margin, y1 + hc_max + margin), hc, margin)


def _pass_depth_mm(meta: dict, k: int) -> float:
    strokes = meta["passes"].get("strokes")
    if isinstance(strokes, list) and 0 < k <= len(strokes) and "depth_mm" in strokes[k - 1]:
        return float(strokes[k - 1]["depth_mm"])
    return k * meta["operating_point"]["infeed_mm"]


def masks(meta: dict, rec: PassRecord) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(air before, air after, contact) boolean masks of the samples of rec."""
    sp = span(meta, rec.index)
    y = rec.y_mm
    return (y < sp.air_mm[0], y > sp.air_mm[1],
            (y > sp.contact_mm[0]) & (y < sp.contact_mm[1]))


def robust_sd(x: np.ndarray) -> float:
    """1.4826 x the median absolute deviation from the median: the standard deviation of
    Gaussian samples, unmoved by a few outliers."""
    if len(x) == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


# ---- validation shared by the three kinds --------------------------------------------------

def _validate(ds: Dataset, data_path: Path, meta_path: Path, lines: dict[int, np.ndarray],
              require_air: bool, line_word: str = "line") -> None:
    meta, rate = ds.meta, ds.rate_hz
    lw = line_word
    n_meta = int(meta["passes"]["n_passes"])
    if len(ds.passes) != n_meta:
        raise DatasetError(data_path, f"{meta_path.name} says passes.n_passes = {n_meta} but "
                           f"the data have {len(ds.passes)} pass"
                           + ("es" if len(ds.passes) != 1 else "")
                           + f" (1..{len(ds.passes)})")
    dt = 1.0 / rate
    tol = 0.01 * dt + 2e-6            # t is printed with 6 decimals in measured.csv
    v_meta = meta["operating_point"]["table_speed_m_per_min"] * 1000 / 60
    y0, y1 = meta["workpiece"]["y_range_mm"]
    prev_end = None
    for rec in ds.passes:
        k, t, ln = rec.index, rec.t_s, lines[rec.index]
        if len(t) < 2:
            raise DatasetError(data_path, f"{len(t)} sample: a pass needs a record", k)
        d = np.diff(t)
        bad = np.flatnonzero(d <= 0)
        if len(bad):
            i = int(bad[0]) + 1
            raise DatasetError(data_path, f"t_s = {t[i]:.9g} after {t[i - 1]:.9g}: time must "
                               "increase within a pass", k, int(ln[i]), lw)
        bad = np.flatnonzero(np.abs(d - dt) > tol)
        if len(bad):
            i = int(bad[0]) + 1
            raise DatasetError(data_path, f"time step {d[i - 1]:.6g} s (t_s = {t[i - 1]:.9g} to "
                               f"{t[i]:.9g}), but sampling.rate_Hz = {rate:g} in "
                               f"{meta_path.name} says {dt:.6g} s", k, int(ln[i]), lw)
        if prev_end is not None:
            gap = t[0] - prev_end - dt
            rs = meta["passes"].get("return_stroke_s")
            if t[0] <= prev_end:
                raise DatasetError(data_path, f"starts at t_s = {t[0]:.9g}, before pass {k - 1} "
                                   f"ends ({prev_end:.9g}): passes out of order", k, int(ln[0]), lw)
            if rs is not None and abs(gap - rs) > 2 * dt + 1e-3 * rs + tol:
                raise DatasetError(data_path, f"starts {gap:.6g} s after pass {k - 1} ends, but "
                                   f"passes.return_stroke_s = {rs:g} in {meta_path.name}",
                                   k, int(ln[0]), lw)
        prev_end = t[-1]
        # table speed and direction
        slope = float(np.polyfit(t - t[0], rec.y_mm, 1)[0])
        if not abs(slope / v_meta - 1) <= 0.01:
            raise DatasetError(data_path, f"the table moves at dy/dt = {slope:.6g} mm/s, but "
                               f"operating_point.table_speed_m_per_min = "
                               f"{meta['operating_point']['table_speed_m_per_min']:g} in "
                               f"{meta_path.name} is {v_meta:.6g} mm/s"
                               + (" (y must rise: passes run along +y)" if slope < 0 else ""), k)
        sp = span(meta, k)
        lo, hi = float(rec.y_mm.min()), float(rec.y_mm.max())
        if not (lo < sp.contact_mm[0] and hi > sp.contact_mm[1]):
            raise DatasetError(data_path, f"y_mm runs from {lo:.6g} to {hi:.6g} mm: the wheel does "
                               f"not cross the workpiece (workpiece.y_range_mm = [{y0:g}, {y1:g}], "
                               f"length_y_mm = {meta['workpiece']['length_y_mm']:g} in "
                               f"{meta_path.name}; contact from {sp.contact_mm[0]:.4g} to "
                               f"{sp.contact_mm[1]:.4g} mm)", k)
        before, after, contact = masks(meta, rec)
        need = max(MIN_AIR_SAMPLES, int(math.ceil(MIN_AIR_S * rate)))
        if require_air:
            for m, side, edge, lim in ((before, "before", "starts", f"y < {sp.air_mm[0]:.4g}"),
                                       (after, "after", "ends", f"y > {sp.air_mm[1]:.4g}")):
                if int(m.sum()) < need:
                    raise DatasetError(
                        data_path, f"no air segment {side} the contact to estimate the "
                        f"amplifier offset from: {int(m.sum())} samples with {lim} mm (the wheel "
                        f"clear of the workpiece: half chord {half_chord_mm(meta['wheel']['diameter_mm'], _pass_depth_mm(meta, k) + 0.005):.3g} mm + margin "
                        f"{sp.margin_mm:.3g} mm), at least {need} needed; the record {edge} at "
                        f"y = {(lo if side == 'before' else hi):.6g} mm", k)
        air = before | after
        f = rec.fn_N
        if int(contact.sum()) == 0:
            raise DatasetError(data_path, "no sample with the wheel over the workpiece", k)
        base = float(np.median(f[air])) if air.any() else 0.0
        noise = robust_sd(f[before]) if before.sum() >= need else 0.0
        level = float(np.median(f[contact])) - base
        thr = CONTACT_SIGMAS * noise if noise > 0 else 1e-6
        if not level > thr:
            raise DatasetError(data_path, f"no contact: the median fn_N with the wheel over "
                               f"the workpiece ({sp.contact_mm[0]:.4g} < y < "
                               f"{sp.contact_mm[1]:.4g} mm) is {level:.3g} N above the air "
                               f"level, not above the noise ({CONTACT_SIGMAS:g} x "
                               f"{noise:.3g} N)", k)


def _passes_from_column(path: Path, cols: dict[str, np.ndarray], lineno: np.ndarray,
                        pcol: str, offset: int) -> list[tuple[int, np.ndarray]]:
    """(pass, row indices) in file order, the pass column checked: integers, starting at
    1 (after offset), each pass one block, in order, none missing."""
    p = cols[pcol] + offset
    bad = np.flatnonzero((p != np.round(p)))
    if len(bad):
        r = int(bad[0])
        raise DatasetError(path, f"{pcol} = {cols[pcol][r]:.9g} is not an integer", None,
                           int(lineno[r]))
    p = p.astype(np.int64)
    if p[0] != 1:
        raise DatasetError(path, f"the first row is pass {p[0]}: passes must be numbered "
                           "1, 2, ..., N in order", int(p[0]), int(lineno[0]))
    d = np.diff(p)
    bad = np.flatnonzero((d < 0) | (d > 1))
    if len(bad):
        r = int(bad[0]) + 1
        skipped = int(p[r - 1]) + 1
        if d[r - 1] < 0 or skipped in set(p[r:].tolist()):
            what = (f"pass {p[r]} after pass {p[r - 1]}: passes out of order (each pass one "
                    "block, 1, 2, ..., N)")
        else:
            what = (f"pass {p[r]} after pass {p[r - 1]}: pass {skipped} is missing (passes "
                    "must be 1, 2, ..., N)")
        raise DatasetError(path, what, int(p[r]), int(lineno[r]))
    starts = np.concatenate([[0], np.flatnonzero(d) + 1, [len(p)]])
    return [(int(p[a]), np.arange(a, b)) for a, b in zip(starts[:-1], starts[1:])]


# ---- measured -------------------------------------------------------------------------------

def read_measured(folder: Path) -> Dataset:
    csv_path, meta_path = folder / "measured.csv", folder / "meta.json"
    for f in (csv_path, meta_path):
        if not f.is_file():
            raise DatasetError(f, "no such file (a measured dataset is a folder with "
                               "measured.csv and meta.json)")
    meta = read_json(meta_path)
    check_meta(meta, meta_path)
    cols, lineno = read_csv(csv_path, list(COLUMNS), COLUMN_UNITS)
    groups = _passes_from_column(csv_path, cols, lineno, "pass", 0)
    a = meta["operating_point"]["infeed_mm"]
    passes, lines = [], {}
    for k, rows in groups:
        passes.append(PassRecord(k, cols["t_s"][rows].copy(), cols["y_mm"][rows].copy(),
                                 cols["fn_N"][rows].copy(), cols["ft_N"][rows].copy(), -k * a))
        lines[k] = lineno[rows]
    name = meta.get("dataset") if isinstance(meta.get("dataset"), str) else folder.name
    ds = Dataset(folder, name, "measured", meta, float(meta["sampling"]["rate_Hz"]), passes)
    _validate(ds, csv_path, meta_path, lines, require_air=True)
    return ds


# ---- derived metas (sim run folders, LCM logs) ---------------------------------------------

def derived_meta(cfg: dict, summary: dict, name: str, rate_hz: float, sensor: str,
                 strokes: list[dict], t_bounds: list[tuple[float, float]]) -> dict:
    """A meta in the measured schema from a run's resolved configuration (summary.json's
    config) and its strokes (summary.json's passes): the record rate as sampling, no
    anti-alias filter, no amplifier; the effects the run had and its grid beside the
    nominal model; each stroke's kind, X, depth and machine direction under passes."""
    w, wp, f, p = cfg["wheel"], cfg["workpiece"], cfg["force"], cfg["programme"]
    spin = int(w.get("spin", 1))
    L = float(wp["length_mm"])
    dirs = [int(s["direction"]) for s in strokes]
    kinds = {spin * d for d in dirs}
    grinding = ("up (conventional)" if kinds == {1} else "down (climb)" if kinds == {-1}
                else "alternating: up on +Y strokes, down on -Y strokes" if spin > 0
                else "alternating: down on +Y strokes, up on -Y strokes")
    gaps = [b[0] - a[1] - 1.0 / rate_hz for a, b in zip(t_bounds[:-1], t_bounds[1:])]
    ret = None if not gaps else max(0.0, round(float(np.median(gaps)), 9))
    effects = {}
    for sec, vals in cfg.items():
        if sec.startswith("effects.") and isinstance(vals, dict) and vals.get("enabled"):
            effects[sec[8:]] = {k: v for k, v in vals.items() if k != "enabled"}
    kc = f.get("contact_stiffness_N_per_um")
    kc = kc if _is_num(kc) else None          # "inf" (rigid) is written as a string
    mach = summary.get("machine") or {}
    km = mach.get("static_stiffness_z_N_per_um") if isinstance(mach, dict) else None
    unb = effects.get("unbalance", {}).get("eccentricity_um", 0.0)
    return {
        "dataset": name,
        "source": sensor,
        "operating_point": {"infeed_mm": float(p["infeed_mm"]),
                            "table_speed_m_per_min": float(p["table_speed_m_per_min"]),
                            "wheel_rpm": float(w["speed_rpm"])},
        "passes": {
            "n_passes": len(strokes),
            "direction": ("+y (wheel centre moves along +y relative to the work)"
                          if set(dirs) == {1} else
                          "machine Y direction per stroke in strokes[].direction; y_mm is "
                          "measured from each stroke's entry edge, so it rises in every pass"),
            "infeed": "nominal infeed per pass; the Z axis of pass k is at k*infeed_mm below "
                      "the initial surface (strokes[].depth_mm: the commanded depth of each "
                      "stroke, spark-out strokes repeat the last); pass k grinds the surface "
                      "left by pass k-1",
            "initial_surface": ("flat" if not wp.get("initial_waviness_um") else
                                f"sinusoidal waviness {wp['initial_waviness_um']:g} um, "
                                f"wavelength {wp['initial_waviness_wavelength_mm']:g} mm"),
            "return_stroke_s": ret,
            "strokes": [{"pass": i + 1, "kind": s.get("kind", "infeed"),
                         "x_mm": s.get("x_mm"), "depth_mm": s.get("depth_mm"),
                         "direction": int(s["direction"])} for i, s in enumerate(strokes)],
        },
        "wheel": {"diameter_mm": float(w["diameter_mm"]), "width_mm": float(w["width_mm"]),
                  "bore_mm": None, "mass_kg": None, "spec": "simulated (libgrind)",
                  "grinding": grinding, "spin": spin},
        "workpiece": {"length_y_mm": L, "width_mm": float(wp["width_mm"]),
                      "height_mm": float(wp["height_mm"]), "material": "simulated (libgrind)",
                      "ground_strip_width_mm": float(w["width_mm"]), "y_range_mm": [0.0, L]},
        "nominal_model": {
            "K_J_per_mm3": float(f["K_J_per_mm3"]), "n": float(f["n"]),
            "mu_Fn_over_Ft": float(f["mu"]),
            "force_law": "Fn = K*b*(Vw*a/Vs)^(1-n) in steady state (eq 13, h in mm), Ft = Fn/mu",
            "machine_static_stiffness_N_per_um": km if _is_num(km) else None,
            "machine_file": (cfg.get("machine") or {}).get("file") or None,
            "contact_stiffness_N_per_um": kc,
            "contact_model": ("one spring in series with the machine" if kc is not None
                              else "rigid contact"),
            # the nominal model is the run's without its effects: they are what ./grind gap
            # is to find; the run's own are kept beside it, for the reader, not the model
            "wheel_unbalance_um": 0.0,
            "run_effects": effects,
            "run_wheel_unbalance_um": float(unb) if effects.get("unbalance") else 0.0,
            "grid": {k: cfg["grid"][k] for k in ("dx_mm", "dy_mm") if k in cfg.get("grid", {})}
                    | {"dt_s": summary.get("dt_s")},
            "filter_tau_s": summary.get("filter_tau_s"),
        },
        "sampling": {"rate_Hz": rate_hz, "daq_rate_Hz": rate_hz, "decimation": 1,
                     "anti_alias": "none",
                     "sensor": sensor,
                     "charge_amplifier": "none (a simulated force: no offset, drift or noise)",
                     "air_before_after_pass_s": None},
        "columns": {c: t.format(L=L) for c, t in COLUMN_TEXT.items()},
    }


def _run_config(folder: Path, why: str) -> tuple[dict, dict, Path]:
    sp = folder / "summary.json"
    if not sp.is_file():
        raise DatasetError(sp, f"no such file: {why}")
    summ = read_json(sp)
    cfg = summ.get("config")
    need = ("wheel", "workpiece", "force", "programme")
    if not isinstance(cfg, dict) or any(not isinstance(cfg.get(s), dict) for s in need):
        raise DatasetError(sp, "no resolved configuration in it (key config with sections "
                           + ", ".join(need) + "): not a ./grind sim or ./grind cosim summary")
    strokes = summ.get("passes")
    if not isinstance(strokes, list) or not strokes or not all(
            isinstance(s, dict) and s.get("direction") in (1, -1) for s in strokes):
        raise DatasetError(sp, "no passes list with each stroke's direction (+1/-1): not a "
                           "./grind sim or ./grind cosim summary")
    if not _is_num(summ.get("dt_s")) or summ["dt_s"] <= 0:
        raise DatasetError(sp, f"dt_s = {summ.get('dt_s')!r}: expected the run's time step > 0")
    return summ, cfg, sp


def _to_dataset_frame(y_machine_mm: np.ndarray, direction: int, L: float) -> np.ndarray:
    return y_machine_mm if direction > 0 else L - y_machine_mm


def _derived(path: Path, kind: str, name: str, summ: dict, cfg: dict, sp: Path, rate: float,
             sensor: str, per_pass: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
             lines: dict[int, np.ndarray], data_path: Path, line_word: str = "line") -> Dataset:
    strokes = summ["passes"]
    if len(per_pass) != len(strokes):
        raise DatasetError(data_path, f"{len(per_pass)} passes in the data, {sp.name} lists "
                           f"{len(strokes)}")
    meta = derived_meta(cfg, summ, name, rate, sensor, strokes,
                        [(float(t[0]), float(t[-1])) for t, *_ in per_pass])
    check_meta(meta, sp)
    spin = meta["wheel"]["spin"]
    L = meta["workpiece"]["length_y_mm"]
    passes = []
    for i, (t, y, fy, fz) in enumerate(per_pass):
        s = strokes[i]
        passes.append(PassRecord(i + 1, t, _to_dataset_frame(y, int(s["direction"]), L),
                                 fz.copy(), -spin * fy, -float(s.get("depth_mm") or 0.0)))
    ds = Dataset(path, name, kind, meta, rate, passes)
    _validate(ds, data_path, sp, lines, require_air=False, line_word=line_word)
    return ds


def read_simrun(folder: Path) -> Dataset:
    """A ./grind sim run folder: forces.csv (t_s, pass (0-based stroke), wheel_y_mm, fy_N,
    fz_N) and summary.json (config, passes, dt_s)."""
    summ, cfg, sp = _run_config(folder, "a ./grind sim run folder has forces.csv and "
                                "summary.json")
    csv_path = folder / "forces.csv"
    cols, lineno = read_csv(csv_path, ["t_s", "pass", "wheel_y_mm", "fy_N", "fz_N"],
                            pass_col="pass", pass_offset=1)
    every = int((cfg.get("output") or {}).get("record_every", 1))
    rate = 1.0 / (summ["dt_s"] * every)
    groups = _passes_from_column(csv_path, cols, lineno, "pass", 1)
    per_pass = [(cols["t_s"][r].copy(), cols["wheel_y_mm"][r].copy(), cols["fy_N"][r].copy(),
                 cols["fz_N"][r].copy()) for _, r in groups]
    lines = {k: lineno[r] for k, r in groups}
    sensor = ("simulated: ./grind sim forces.csv, machine-frame force of the workpiece on the "
              "wheel (fn_N = fz_N, ft_N = -spin * fy_N), every record_every-th step")
    return _derived(folder, "simrun", folder.name, summ, cfg, sp, rate, sensor, per_pass,
                    lines, csv_path)


def read_lcmlog(log: Path) -> Dataset:
    """An LCM log of ./grind cosim (the file, or the run folder holding cosim.lcmlog); the
    configuration from the run folder's summary.json.  Every step of each segment (pass)
    must be in the log, but for a few missing (LOG_LOST_FRACTION, filled in):
    axis_state_t (cmd_y_m, the commanded Y) and process_force_t (out[OUT_FY], out[OUT_FZ],
    the filtered machine-frame force), joined on the step."""
    from .. import lcmlog
    folder = log.parent
    summ, cfg, sp = _run_config(folder, "the configuration of the run (./grind cosim writes "
                                "summary.json beside cosim.lcmlog)")
    dt = float(summ["dt_s"])
    try:
        axis_t, force_t = lcmlog._grindmsg()
        ev = lcmlog.read_events(log)
    except lcmlog.LogError as e:
        msg = str(e)
        raise DatasetError(log, msg[len(str(log)) + 2:] if msg.startswith(str(log)) else msg) from None
    axis: dict[int, tuple[int, float]] = {}
    force: dict[int, tuple[int, float, float]] = {}
    import struct
    for num, ch, data, _off in ev.events:
        try:
            if ch == lcmlog.AXIS:
                m = axis_t.decode(data)
                if not m.flags and math.isfinite(m.cmd_y_m):
                    axis.setdefault(m.step, (m.segment_start, m.cmd_y_m))
            elif ch == lcmlog.FORCE:
                m = force_t.decode(data)
                fy, fz = m.out[force_t.OUT_FY], m.out[force_t.OUT_FZ]
                if m.status == 0 and math.isfinite(fy) and math.isfinite(fz):
                    force.setdefault(m.step, (m.segment_start, fy, fz))
        except (ValueError, struct.error):
            continue                     # a damaged event: its step is missing below
    if not axis or not force:
        raise DatasetError(log, f"no {lcmlog.AXIS if not axis else lcmlog.FORCE} events: not "
                           "a ./grind cosim log")
    steps = np.array(sorted(set(axis) & set(force)), dtype=np.int64)
    seg = np.array([axis[s][0] for s in steps], dtype=np.int64)
    segs = sorted(set(seg.tolist()))
    strokes = summ["passes"]
    per_pass, lines = [], {}
    filled: list[int] = []
    for i, s0 in enumerate(segs):
        sel = steps[seg == s0]
        want = (int(strokes[i]["steps"]) if i < len(strokes) and _is_num(strokes[i].get("steps"))
                else int(sel[-1] - s0 + 1))
        full = np.arange(s0, s0 + want)
        have = np.isin(full, sel)
        missing = int(want - have.sum())
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[1], have.astype(int), [1]]))))
        longest = int(runs[::2].max()) if missing else 0
        if missing > max(1, LOG_LOST_FRACTION * want) or longest > LOG_LOST_RUN:
            raise DatasetError(log, f"{missing} of its {want} steps are missing from the log "
                               f"(the longest gap {longest} steps; at most "
                               f"{LOG_LOST_FRACTION:.0%} and runs of {LOG_LOST_RUN} are filled in)"
                               + (f"; {ev.truncated}" if ev.truncated else ""), i + 1)
        ys = np.array([axis[s][1] for s in sel]) * 1e3
        fy = np.array([force[s][1] for s in sel])
        fz = np.array([force[s][2] for s in sel])
        if missing:
            ys, fy, fz = (np.interp(full, sel, v) for v in (ys, fy, fz))
        filled.append(missing)
        per_pass.append((full * dt, ys, fy, fz))
        lines[i + 1] = full              # "line" numbers of a log are its steps
    sensor = ("simulated: ./grind cosim LCM log, process_force_t.out[] machine-frame force of "
              "the workpiece on the wheel (fn_N = out[OUT_FZ], ft_N = -spin * out[OUT_FY]), "
              "every step" + ("; steps missing from the log, per pass " + str(filled)
                              + ", filled in by linear interpolation" if any(filled) else ""))
    name = folder.name if log.name == "cosim.lcmlog" else log.stem
    return _derived(log, "lcmlog", name, summ, cfg, sp, 1.0 / dt, sensor, per_pass, lines, log,
                    "step")


# ---- the one entry point -----------------------------------------------------------------------

def read(path) -> Dataset:
    """The MEASURED input at path: a measured dataset folder (or its measured.csv or
    meta.json), a ./grind cosim LCM log (the file, or its run folder), or a ./grind sim run
    folder (or its forces.csv or summary.json).  DatasetError for anything unusable."""
    from .. import lcmlog
    p = Path(path)
    if p.is_dir():
        if (p / "measured.csv").exists() or (p / "meta.json").exists():
            return read_measured(p)
        if (p / "cosim.lcmlog").exists():
            return read_lcmlog(p / "cosim.lcmlog")
        if (p / "forces.csv").exists() or (p / "summary.json").exists():
            return read_simrun(p)
        raise DatasetError(p, "not a dataset: no measured.csv + meta.json (measured), "
                           "cosim.lcmlog (./grind cosim) or forces.csv + summary.json "
                           "(./grind sim) in it")
    if p.is_file():
        if p.name in ("measured.csv", "meta.json"):
            return read_measured(p.parent)
        if lcmlog.looks_like_log(p):
            return read_lcmlog(p)
        if p.name in ("forces.csv", "summary.json"):
            return read_simrun(p.parent)
        raise DatasetError(p, "not a dataset file: expected a dataset folder, measured.csv, "
                           "meta.json, an LCM log, or a ./grind sim run folder")
    raise DatasetError(p, "no such file or folder")
