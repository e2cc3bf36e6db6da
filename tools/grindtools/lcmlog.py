"""Reading the co-simulation's LCM logs (./grind cosim: DIR/cosim.lcmlog) for ./grind identify.

The log file format (LCM's, as lcm-logger writes it) is parsed here directly rather than
through lcm.EventLog, so that a damaged file can be read up to and past the damage and the
damage reported with its byte offsets: every event is

    uint32 sync 0xEDA1DA01 | int64 event number | int64 utime | int32 channel length |
    int32 data length | channel | data                                   (big-endian)

Garbage between events is skipped to the next sync word (and reported); an incomplete last
event (a file cut short) is dropped (and reported).  The payloads are decoded with the
Python bindings lcm-gen made for package grindmsg (build/lcmtypes/python, or
$GRIND_BUILD/lcmtypes/python).

From GRIND_AXIS_STATE (axis_state_t) and GRIND_PROCESS_FORCE (process_force_t), joined on
the step number, per stroke (the segments of the setpoint source, by their first step
segment_start, numbered in order):

    t_s                 step * dt (dt: cfg.dt_s of the run.conf beside the log, else --dt-s)
    fn_N, ft_N          process_force_t.raw[OUT_FN], raw[OUT_FT] (the unfiltered force)
    table speed         |change of cmd_y_m per step| / (steps between samples * dt)
    wheel speed         omega_rad_per_s * 60 / (2 pi)
    nominal infeed      the stroke's depth -cmd_z_m less the deepest earlier stroke's at the
                        same x_m (0: a spark-out stroke)

A stroke's segment also holds the return after it when the programme has one (the wheel
lifted, return.time_s in run.conf): its steps with the wheel above the top face
(cmd_z_m > 0) are not the stroke's when its depth and X are taken, and its zero forces
are outside any steady window.
"""

from __future__ import annotations

import math
import os
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SYNC = 0xEDA1DA01
SYNC_BYTES = struct.pack(">I", SYNC)
HEADER = struct.Struct(">IqqII")
AXIS, FORCE = "GRIND_AXIS_STATE", "GRIND_PROCESS_FORCE"
MAX_CHANNEL, MAX_DATA = 256, 64 << 20


class LogError(Exception):
    """The log cannot be used at all; the message names the file."""


@dataclass
class Damage:
    offset: int                 # byte offset of the bad region
    length: int                 # bytes skipped
    prev_event: int | None      # event number before and after it (None: none)
    next_event: int | None
    what: str


@dataclass
class Events:
    events: list[tuple[int, str, bytes, int]]   # (event number, channel, data, byte offset)
    damage: list[Damage] = field(default_factory=list)
    truncated: str | None = None                # the message, when the last event is cut
    utimes: list[int] = field(default_factory=list)   # each event's timestamp, us


def looks_like_log(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(4) == SYNC_BYTES
    except OSError:
        return False


def read_events(path: Path) -> Events:
    """Every readable event of the file, and where it is damaged."""
    try:
        buf = path.read_bytes()
    except OSError as e:
        raise LogError(f"{path}: cannot read: {e.strerror}") from None
    if not buf:
        raise LogError(f"{path}: empty file (not an LCM log)")
    out = Events([])
    pos, n = 0, len(buf)
    prev: int | None = None
    bad_at: int | None = None

    def close_bad(end: int, next_event: int | None) -> None:
        nonlocal bad_at
        if bad_at is not None:
            out.damage.append(Damage(bad_at, end - bad_at, prev, next_event,
                                     f"{end - bad_at} bytes at byte {bad_at} that are not an "
                                     "LCM event (skipped)"))
            bad_at = None

    while pos < n:
        if n - pos < HEADER.size:
            if buf[pos:pos + 4] == SYNC_BYTES[:min(4, n - pos)] and bad_at is None:
                out.truncated = (f"the last event (at byte {pos}) is cut short: {n - pos} bytes "
                                 f"of its {HEADER.size}-byte header (file truncated?)")
            else:
                bad_at = pos if bad_at is None else bad_at
            break
        sync, num, ut, clen, dlen = HEADER.unpack_from(buf, pos)
        if sync != SYNC or not 0 < clen <= MAX_CHANNEL or dlen > MAX_DATA:
            if bad_at is None:
                bad_at = pos
            nxt = buf.find(SYNC_BYTES, pos + 1)
            pos = n if nxt < 0 else nxt
            continue
        end = pos + HEADER.size + clen + dlen
        if end > n:
            if bad_at is None:
                out.truncated = (f"the last event (number {num}, at byte {pos}) is cut short: "
                                 f"{n - pos} of its {end - pos} bytes (file truncated?)")
                break
            # a sync word inside garbage: keep looking
            nxt = buf.find(SYNC_BYTES, pos + 1)
            pos = n if nxt < 0 else nxt
            continue
        try:
            ch = buf[pos + HEADER.size:pos + HEADER.size + clen].decode("ascii")
        except UnicodeDecodeError:
            bad_at = pos if bad_at is None else bad_at
            nxt = buf.find(SYNC_BYTES, pos + 1)
            pos = n if nxt < 0 else nxt
            continue
        close_bad(pos, num)
        out.events.append((num, ch, buf[pos + HEADER.size + clen:end], pos))
        out.utimes.append(ut)
        prev = num
        pos = end
    close_bad(n, None)
    return out


def _grindmsg():
    try:
        from grindmsg import axis_state_t, process_force_t
        return axis_state_t, process_force_t
    except ImportError:
        pass
    from .config import ROOT
    env = os.environ.get("GRIND_BUILD")
    for b in ([Path(env)] if env else []) + [ROOT / "build", ROOT / "build-lcm"]:
        p = b / "lcmtypes" / "python"
        if (p / "grindmsg" / "axis_state_t.py").exists():
            sys.path.insert(0, str(p))
            from grindmsg import axis_state_t, process_force_t
            return axis_state_t, process_force_t
    raise LogError("the LCM message bindings (package grindmsg) are not built: ./grind build "
                   "generates them into build/lcmtypes/python")


def read_run_conf(path: Path) -> dict[str, float]:
    """The cfg.* numbers of a run.conf, "cfg." stripped: the keys the file has, as libgrind
    reads them (grind/runconf.h, the daemons' own parser: hexadecimal floats exact).  Lines
    or cfg.* keys the daemons would refuse are refused alike: LogError with the library's
    message, which names the file and line."""
    from . import native
    try:
        rc = native.RunConf.from_file(path)
        cfg = rc.config()
    except native.GrindError as e:
        msg = str(e)
        raise LogError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return {name: float(getattr(cfg, name)) for name, _ in native.Config._fields_
            if rc.get("cfg." + name) is not None}


def _steps_gap(path: Path, axis: set[int], force: set[int]) -> str | None:
    """A warning when the log's steps are not contiguous: a lockstep log of ./grind cosim
    holds an axis state and a process force for every step from 0 (to the run's last,
    summary.json's "steps" when it lies beside the log); None when it does."""
    have = axis & force
    last = max(axis | force, default=-1)
    total = last + 1
    summ = path.parent / "summary.json"
    if summ.is_file():
        try:
            import json
            n = json.loads(summ.read_text(encoding="utf-8")).get("steps")
            if isinstance(n, int) and n > 0:
                total = max(total, n)
        except (OSError, ValueError, AttributeError):
            pass                                 # no usable summary: the log's own span
    # Counted over the steps the log has, never over the span 0..total: one corrupted
    # step number (2**62) must not make a set of that many steps (tests/fuzz, lcm_log:
    # set(range(total)) ran out of memory).
    def within(steps: set[int]) -> int:
        return sum(1 for s in steps if 0 <= s < total)

    missing = total - within(have)
    if missing <= 0:
        return None
    first = 0
    for s in sorted(k for k in have if 0 <= k < total):
        if s != first:
            break
        first += 1
    return (f"{path}: the log's steps are not contiguous: {missing} of steps 0..{total - 1} "
            f"lack an axis state or a process force (the first: step {first}; "
            f"{total - within(axis)} without an axis state, "
            f"{total - within(force)} without a force): the passes are judged on "
            "the steps present")


@dataclass
class Stroke:
    """One pass of the log as series (SI except the speeds, in the import's units)."""
    index: int
    t_s: np.ndarray
    fn_N: np.ndarray
    ft_N: np.ndarray
    table_speed_m_per_min: np.ndarray
    wheel_speed_rpm: np.ndarray
    nominal_infeed_mm: float
    problem: str | None = None


@dataclass
class Log:
    path: Path
    dt_s: float
    dt_source: str
    run_conf: dict[str, float]
    strokes: list[Stroke]
    warnings: list[str]


def read(path: Path, dt_s: float | None = None) -> Log:
    """The passes of one LCM log; LogError naming the file if it cannot be used at all.
    Damage that spoils a pass is that pass's problem; other damage is a warning."""
    conf_path = path.parent / "run.conf"
    conf: dict[str, float] = {}
    warnings: list[str] = []
    if conf_path.is_file():
        conf = read_run_conf(conf_path)
    if dt_s is not None and not (dt_s > 0 and math.isfinite(dt_s)):
        raise LogError(f"{path}: --dt-s {dt_s:g}: must be a positive number")
    if "dt_s" in conf and conf["dt_s"] > 0:
        # The run's own dt wins: runs of different table speeds have different steps.
        dt, how = conf["dt_s"], str(conf_path)
        if dt_s is not None and abs(dt - dt_s) > 1e-9 * dt:
            warnings.append(f"{path}: --dt-s {dt_s:g} differs from cfg.dt_s = {dt:g} in "
                            f"{conf_path}: the run.conf's is used")
    elif dt_s is not None:
        dt, how = dt_s, "--dt-s"
    else:
        where = (f"{conf_path} has no cfg.dt_s" if conf_path.is_file()
                 else f"no run.conf beside it ({conf_path})")
        raise LogError(f"{path}: the step length dt is unknown ({where}): give --dt-s DT "
                       "(the run's cfg.dt_s, seconds)")
    axis_t, force_t = _grindmsg()
    ev = read_events(path)
    if not ev.events:
        raise LogError(f"{path}: no LCM events in it (not an LCM log, or all corrupt"
                       + (f": {ev.damage[0].what}" if ev.damage else "") + ")")
    if ev.truncated:
        warnings.append(f"{path}: {ev.truncated}: dropped; the events before it are used")
    # event number -> pass, for placing damage
    axis: dict[int, tuple] = {}
    force: dict[int, tuple] = {}
    pass_of_event: dict[int, int] = {}
    bad_decode: dict[str, list[int]] = {AXIS: [], FORCE: []}
    bad_value: dict[str, list[int]] = {AXIS: [], FORCE: []}
    channels: dict[str, int] = {}
    for num, ch, data, _off in ev.events:
        channels[ch] = channels.get(ch, 0) + 1
        if ch not in (AXIS, FORCE):
            continue
        try:
            m = (axis_t if ch == AXIS else force_t).decode(data)
        except (ValueError, struct.error):
            bad_decode[ch].append(num)
            continue
        if ch == AXIS:
            row = (m.segment_start, m.cmd_y_m, m.cmd_z_m, m.x_m, m.omega_rad_per_s)
            ok = (0 <= m.segment_start <= m.step and not m.flags
                  and all(math.isfinite(v) for v in row[1:]))
            store = axis
        else:
            row = (m.segment_start, m.raw[force_t.OUT_FN], m.raw[force_t.OUT_FT], m.status)
            ok = (0 <= m.segment_start <= m.step and m.status == 0
                  and all(math.isfinite(v) for v in row[1:3]))
            store = force
        if not ok:
            bad_value[ch].append(num)
            continue
        pass_of_event[num] = m.segment_start
        store.setdefault(m.step, row)            # a re-sent step: the first is kept
    # A segment is real when its first step's own events name it, or when at least three
    # steps carry it (its first step's events lost): a bit flipped in segment_start makes
    # one step claim a segment nothing else confirms (a phantom pass): dropped, counted.
    support: dict[int, int] = {}
    for store in (axis, force):
        for k, r in store.items():
            support[r[0]] = support.get(r[0], 0) + 1
    real = {seg for seg, n in support.items()
            if n >= 3 or axis.get(seg, (None,))[0] == seg or force.get(seg, (None,))[0] == seg}
    phantom = 0
    for ch, store in ((AXIS, axis), (FORCE, force)):
        for k in [k for k, r in store.items() if r[0] not in real]:
            del store[k]
            phantom += 1
    # Events of a segment that is no stroke (a phantom's, or a re-sent step's other
    # segment, whose row was not kept: the fuzz target lcm_log found the KeyError below)
    # place no damage.
    pass_of_event = {e: seg for e, seg in pass_of_event.items() if seg in real}
    if phantom:
        warnings.append(f"{path}: {phantom} events name a segment no other event confirms (a "
                        "corrupted segment_start): dropped")
    # Segments by their first step -> strokes 0, 1, ... in order.
    rank = {seg: i for i, seg in enumerate(sorted({r[0] for r in axis.values()}
                                                  | {r[0] for r in force.values()}))}
    for store in (axis, force):
        for k, r in store.items():
            store[k] = (rank[r[0]],) + r[1:]
    pass_of_event = {e: rank[seg] for e, seg in pass_of_event.items() if seg in rank}
    # the channel names are the file's bytes (any ASCII, control characters too): escaped
    # before they reach a message (found by the lcm_log fuzz target)
    from .identify import shown
    have = ", ".join(f"{shown(c, 80)} ({k})" for c, k in sorted(channels.items()))
    for ch, store in ((AXIS, axis), (FORCE, force)):
        if not store:
            raise LogError(f"{path}: no {'decodable ' if bad_decode[ch] else ''}{ch} events "
                           f"(the channels in the log: {have}); identify needs {AXIS} and "
                           f"{FORCE}")
    for ch in (AXIS, FORCE):
        if bad_decode[ch]:
            warnings.append(f"{path}: {len(bad_decode[ch])} {ch} events do not decode as "
                            f"{'axis_state_t' if ch == AXIS else 'process_force_t'} (first: event "
                            f"{bad_decode[ch][0]}): dropped")
        if bad_value[ch]:
            warnings.append(f"{path}: {len(bad_value[ch])} {ch} events with a bad value (negative "
                            f"step, non-finite number or error status; first: event "
                            f"{bad_value[ch][0]}): dropped")
    # Damage: which passes it touches (the events on either side of it).
    nums = sorted(pass_of_event)
    spoiled: dict[int, str] = {}

    def near(e: int | None, after: bool) -> int | None:
        if e is None or not nums:
            return None
        i = np.searchsorted(nums, e, side="left" if after else "right")
        i = i if after else i - 1
        return pass_of_event[nums[i]] if 0 <= i < len(nums) else None

    for d in ev.damage:
        if d.next_event is None:
            # after the last event: nothing follows that could be lost but the log's tail
            # (a pass whose exit is missing is left out by the steady-state search)
            warnings.append(f"{path}: {d.what} after the last event (number {d.prev_event})")
            continue
        lost = d.next_event - (d.prev_event + 1 if d.prev_event is not None else 0)
        msg = f"{path}: {d.what}" + (f", {lost} events lost" if lost else "")
        if lost == 0:
            warnings.append(msg + " (no event lost)")
            continue
        touched = {p for p in (near(d.prev_event, False), near(d.next_event, True)) if p is not None}
        if not touched:
            warnings.append(msg)
        for p in touched:
            spoiled.setdefault(p, msg)
    for ch in (AXIS, FORCE):
        for e in bad_decode[ch]:
            for p in {near(e, False), near(e, True)} - {None}:
                spoiled.setdefault(p, f"{path}: {ch} event {e} does not decode (corrupt)")
    # Per stroke series.
    steps = np.array(sorted(set(axis) & set(force)), dtype=np.int64)
    only_axis = sorted(set(axis) - set(force))
    strokes: list[Stroke] = []
    pidx = np.array([axis[s][0] for s in steps], dtype=np.int64)
    all_passes = sorted({r[0] for r in axis.values()} | {r[0] for r in force.values()})
    deepest: dict[float, float] = {}
    for p in all_passes:
        sel = steps[pidx == p]
        a_steps = np.array(sorted(s for s, r in axis.items() if r[0] == p), dtype=np.int64)
        cutting = [s for s in a_steps if axis[s][2] <= 0]   # not a return's lifted steps
        if cutting:
            a_steps = np.array(cutting, dtype=np.int64)
        if len(a_steps):
            depth = -float(np.median([axis[s][2] for s in a_steps]))
            xkey = round(float(np.median([axis[s][3] for s in a_steps])), 7)
        else:
            depth, xkey = float("nan"), None
        if xkey is not None:
            cut = depth - deepest.get(xkey, 0.0)
            deepest[xkey] = max(deepest.get(xkey, 0.0), depth)
        else:
            cut = float("nan")
        problem = spoiled.get(p)
        if len(sel) < 2:
            problem = problem or (f"{path}: pass {p}: "
                                  + (f"no {FORCE} events for it" if len(a_steps) else
                                     f"no {AXIS} events for it") + f" ({len(sel)} steps with both)")
            strokes.append(Stroke(p, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0),
                                  np.zeros(0), cut * 1e3, problem))
            continue
        fa = np.array([force[s][1:3] for s in sel])
        y = np.array([axis[s][1] for s in sel])
        om = np.array([axis[s][4] for s in sel])
        dstep = np.diff(sel).astype(float)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # checked below
            v = np.abs(np.diff(y)) / (dstep * dt)
        v = np.concatenate([v[:1], v])            # the first sample: the next one's speed
        lost = int(dstep.sum() - len(dstep))
        if lost > 0.2 * (len(sel) + lost):
            problem = problem or (f"{path}: pass {p}: {lost} of its {len(sel) + lost} steps "
                                  "missing from the log (more than 20 %)")
        elif lost:
            # ./grind cosim's logs hold every step (the daemons write them, docs/cosim.md);
            # a log of another recorder (lcm-logger on the group drops datagrams under
            # load) or an edited one may not.  The time base is the step number, so a gap
            # is only fewer samples.
            warnings.append(f"{path}: pass {p}: {lost} of its {len(sel) + lost} steps are "
                            "missing from the log; the pass is judged on the rest")
        with np.errstate(over="ignore", invalid="ignore"):
            series = {"t_s": sel * dt, "table speed": v * 60.0,
                      "wheel speed": om * 60.0 / (2 * math.pi)}
        bad = [k for k, a in series.items() if not np.isfinite(a).all()]
        if bad:
            # finite positions and speeds whose differences or units overflow (cmd_y_m of
            # 1e308 m; found by the lcm_log fuzz target): a corrupt log, not a measurement
            problem = problem or (f"{path}: pass {p}: its {' and '.join(bad)} "
                                  f"{'are' if len(bad) > 1 else 'is'} not finite (cmd_y_m up "
                                  f"to {np.max(np.abs(y)):.3g} m, omega up to "
                                  f"{np.max(np.abs(om)):.3g} rad/s: a corrupt log)")
        strokes.append(Stroke(p, series["t_s"], fa[:, 0], fa[:, 1], series["table speed"],
                              series["wheel speed"], cut * 1e3, problem))
    gap = _steps_gap(path, set(axis), set(force))
    if gap:
        warnings.append(gap)
    if only_axis:
        k = len(only_axis)
        warnings.append(f"{path}: {k} step{'s have' if k > 1 else ' has'} an axis state but no "
                        "process force (dropped)")
    return Log(path, dt, how, conf, strokes, warnings)
