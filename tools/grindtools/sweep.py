"""./grind sweep SPEC.toml --out DIR: many ./grind sim runs over a grid or a list of
configuration values, on Dask distributed, resumable.

Why a module of its own: a stability map, a Table 1 campaign per machine or a study of a
grid parameter is hundreds of independent simulations; each one is exactly a `./grind sim`
run (the same code path: its argument list is parsed by the sim subcommand's parser and run
by cmd_sim, inside a Dask worker process), so any point can be rerun by hand with the
command sweep.json records for it.

The SPEC (docs/sweep.md) is read and every value checked against the configuration schema
before anything runs; each point's configuration is then made and checked again by
`./grind sim` itself in the worker, so a combination the library refuses (a grid that does
not divide the wheel, a machine that diverges) is a failed point with its message, and the
sweep goes on.  DIR holds:

  sweep.json     the points (name, values, the ./grind sim command) and the spec's hash
  points/NAME/   one ./grind sim run folder per point; it appears whole (outputs.staged
                 renames a complete folder into place), so a point is finished exactly
                 when its folder exists: that is what a rerun skips
  sweep.csv      one row per point: the swept keys, the summary figures, status, error
  failed.json    the failed points and their messages
  sweep.png      the chosen figure over the swept keys (a heat map, or a line)

Points run in worker processes, one thread each (matplotlib's pyplot, which the pictures
use, is not thread-safe; the library itself keeps no global state): a LocalCluster of one
worker per core by default, or an existing cluster (--scheduler ADDRESS) whose workers see
the same files (the tools, the SPEC's files, DIR).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import config as cfgmod

FORMAT = 1                      # sweep.json's format
TOP_KEYS = {"description": "a string",
            "config": "a config file or a list of them (TOML, relative to the SPEC's folder)",
            "plot": "the figure sweep.png shows: one of the figures of sweep.csv",
            "set": "a table of SECTION.KEY = value for every point",
            "grid": "a table of SECTION.KEY = [values ...]: their cartesian product",
            "point": "an array of tables [[point]], each SECTION.KEY = value (and name)"}
# The figures of sweep.csv, from each point's summary.json (name in the csv, key path).
FIGURES = [("fn_mean_N", ("fn_mean_N",)), ("ft_mean_N", ("ft_mean_N",)),
           ("torque_mean_Nm", ("torque_mean_Nm",)),
           ("mrr_mean_mm3_per_s", ("mrr_mean_mm3_per_s",)),
           ("removed_volume_mm3", ("removed_volume_mm3",)),
           ("actual_infeed_um", ("actual_infeed_um",)),
           ("contact_deflection_mean_um", ("contact_deflection_mean_um",)),
           ("machine_dz_mean_um", ("machine_dz_mean_um",)),
           ("waviness_wt_um", ("waviness_wt_um",)), ("waviness_wa_um", ("waviness_wa_um",)),
           ("surface_sa_um", ("surface_sa_um",)), ("surface_sq_um", ("surface_sq_um",)),
           ("surface_sz_um", ("surface_sz_um",)),
           ("contact_not_converged", ("warnings", "contact_not_converged")),
           ("non_finite_pose", ("warnings", "non_finite_pose")),
           ("steps", ("steps",)), ("wall_time_s", ("wall_time_s",))]
FIGURE_NAMES = [n for n, _ in FIGURES]
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


class SpecError(cfgmod.ConfigError):
    """A SPEC (or DIR) problem: the file, the key, the value and what is allowed."""


@dataclass
class Point:
    name: str
    values: dict[str, Any]            # the swept keys' values, as the SPEC gives them
    overrides: dict[str, Any]         # every key the point sets ([set], point, grid), checked


@dataclass
class Spec:
    path: Path
    files: list[Path]                 # config files, absolute
    points: list[Point]
    swept: list[str]                  # keys that vary between points: [[point]]'s, [grid]'s
    grid_keys: list[str]              # [grid]'s, in SPEC order
    description: str
    plot: str
    digest: str                       # what a resumed sweep must match
    identity: dict                    # what the digest is made of (for the refusal's detail)


# ---- reading and checking the SPEC ----

def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """{"wheel": {"speed_rpm": 1}} and {"wheel.speed_rpm": 1} both as "wheel.speed_rpm"."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, name))
        else:
            out[name] = v
    return out


def _check_key(base: cfgmod.Config, where: str, dotted: str, value: Any) -> Any:
    """value checked and coerced as a ./grind sim --set of dotted would be (the schema's
    message names where, the key, the value and what is allowed)."""
    section, _, key = dotted.rpartition(".")
    if not section:
        have = [s for s, keys in cfgmod.schema().items() if dotted in keys]
        hint = f" (e.g. {have[0]}.{dotted})" if have else ""
        raise SpecError(f"{where}: {dotted!r} is not SECTION.KEY{hint}; the configuration's "
                        "keys are params/default.toml's and ./grind effects'")
    if isinstance(value, (list, dict)):
        raise SpecError(f"{where}: {dotted} = {value!r}: expected one value (a number, a "
                        "string, true or false)")
    layer = ({"effects": {section[8:]: {key: value}}} if section.startswith("effects.")
             else {section: {key: value}})
    merged = cfgmod.merge(base, layer, where)
    return merged[section][key]


def _is_path(dotted: str) -> bool:
    section, _, key = dotted.rpartition(".")
    return cfgmod.schema().get(section, {}).get(key) is cfgmod.PATH


def _render(v: Any) -> str:
    """A checked value as ./grind sim --set takes it back unchanged."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _tag(v: Any) -> str:
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = format(v, "g")
    elif isinstance(v, str) and ("/" in v or v.endswith(".toml")):
        s = Path(v).stem or "none"
    else:
        s = str(v) if v != "" else "none"
    return re.sub(r"[^A-Za-z0-9.+-]", "_", s)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_spec(path: str | os.PathLike[str]) -> Spec:
    """The SPEC read and checked: every key and value against the schema, every file
    there, before anything runs.  Raises SpecError naming the file, the table, the key,
    the value and what is allowed."""
    p = Path(path)
    if not p.is_file():
        raise SpecError(f"{p}: no such file (the sweep's SPEC, TOML: docs/sweep.md)")
    raw = cfgmod.read_toml(p)
    here = p.resolve().parent
    for k in raw:
        if k not in TOP_KEYS:
            raise SpecError(f"{p}: unknown {'table' if isinstance(raw[k], dict) else 'key'} "
                            f"{k!r}; a sweep SPEC has: " +
                            "; ".join(f"{n} ({a})" for n, a in TOP_KEYS.items()))
    if "description" in raw and not isinstance(raw["description"], str):
        raise SpecError(f"{p}: description = {raw['description']!r}: expected a string")

    files_raw = raw.get("config", [])
    if isinstance(files_raw, str):
        files_raw = [files_raw]
    if not isinstance(files_raw, list) or not all(isinstance(f, str) and f for f in files_raw):
        raise SpecError(f"{p}: config = {raw.get('config')!r}: expected {TOP_KEYS['config']}")
    files = [(here / f).resolve() for f in files_raw]
    base = cfgmod.merge(cfgmod.effect_defaults(), cfgmod.read_toml(cfgmod.DEFAULTS),
                        str(cfgmod.DEFAULTS))
    for given, f in zip(files_raw, files):
        if not f.is_file():
            raise SpecError(f"{p}: config = {given!r}: no such file ({f})")
        base = cfgmod.merge(base, cfgmod.read_toml(f), str(f))

    def table(name: str) -> dict[str, Any]:
        t = raw.get(name, {})
        if not isinstance(t, dict):
            raise SpecError(f"{p}: {name} = {t!r}: expected {TOP_KEYS[name]}")
        return _flatten(t)

    def checked(where: str, key: str, value: Any) -> Any:
        v = _check_key(base, where, key, value)
        if _is_path(key) and v:
            f = (here / v).resolve()
            if not f.is_file():
                raise SpecError(f"{where}: {key} = {value!r}: no such file ({f}); paths are "
                                "relative to the SPEC's folder")
            if key == "machine.file":
                from . import machine
                machine.load(str(f))        # the machine file's own checks, naming it
            v = str(f)
        return v

    common = {k: checked(f"{p} [set]", k, v) for k, v in table("set").items()}

    grid_raw = table("grid")
    grid: dict[str, list[tuple[Any, Any]]] = {}
    for k, vals in grid_raw.items():
        where = f"{p} [grid]"
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}: {k} = {vals!r}: expected a non-empty list of values, "
                            f"e.g. {k} = [1, 2]")
        if k in common:
            raise SpecError(f"{where}: {k} is also in [set]; a swept key takes its values "
                            "from [grid] only: remove one")
        seen = []
        for v in vals:
            c = checked(where, k, v)
            if c in seen:
                raise SpecError(f"{where}: {k} = {vals!r}: the value {v!r} is listed twice")
            seen.append(c)
        grid[k] = [(v, c) for v, c in zip(vals, seen)]

    pts_raw = raw.get("point", [])
    if not isinstance(pts_raw, list) or not all(isinstance(t, dict) for t in pts_raw):
        raise SpecError(f"{p}: point: expected {TOP_KEYS['point']}")
    listed: list[tuple[str | None, dict[str, tuple[Any, Any]]]] = []
    names_seen: set[str] = set()
    for i, t in enumerate(pts_raw):
        where = f"{p} [[point]] #{i + 1}"
        t = dict(t)
        name = t.pop("name", None)
        if name is not None:
            if not isinstance(name, str) or not NAME_RE.match(name) or len(name) > 64:
                raise SpecError(f"{where}: name = {name!r}: expected up to 64 letters, digits, "
                                "'.', '_', '+', '-' (a folder name), not starting with '.'")
            if name in names_seen:
                raise SpecError(f"{where}: name = {name!r}: two points have this name")
            names_seen.add(name)
            where = f"{p} [[point]] {name!r}"
        vals = {}
        for k, v in _flatten(t).items():
            if k in grid:
                raise SpecError(f"{where}: {k} is swept in [grid]; a point cannot also set it")
            vals[k] = (v, checked(where, k, v))
        listed.append((name, vals))
    if not listed:
        listed = [(None, {})]

    swept: list[str] = []                 # point keys whose value is not the same in all
    for _, vals in listed:
        for k in vals:
            seen = {json.dumps(v[k][1]) if k in v else None for _, v in listed}
            if k not in swept and len(seen) > 1:
                swept.append(k)
    swept += list(grid)

    combos = list(itertools.product(*grid.values())) if grid else [()]
    n = len(listed) * len(combos)
    if n > 100_000:
        raise SpecError(f"{p}: {n} points; allowed are at most 100000 (split the sweep)")
    width = max(3, len(str(n)))
    points: list[Point] = []
    for name, vals in listed:
        for combo in combos:
            k = len(points)
            over = dict(common)
            over.update({key: c for key, (_, c) in vals.items()})
            over.update({key: c for key, (_, c) in zip(grid, combo)})
            shown = {key: v for key, (v, _) in vals.items() if key in swept}
            shown.update({key: v for key, (v, _) in zip(grid, combo)})
            tag = "_".join(f"{key.rpartition('.')[2]}{_tag(v)}" for key, v in shown.items()
                           if key in grid or name is None)
            nm = "_".join(x for x in (f"p{k + 1:0{width}d}", name, tag) if x)
            if len(nm) > 120:
                nm = nm[:120].rstrip("_.-")
            points.append(Point(nm, shown, over))

    plot = raw.get("plot", "fn_mean_N")
    if plot not in FIGURE_NAMES:
        raise SpecError(f"{p}: plot = {plot!r}: expected one of " + ", ".join(FIGURE_NAMES))

    machines = sorted({v for pt in points for k, v in pt.overrides.items()
                       if _is_path(k) and v} | ({base["machine"]["file"]}
                                                if base["machine"]["file"] else set()))
    identity = {
        "format": FORMAT,
        "defaults_and_config_files": base,
        "config_files": [[str(f), _sha256(f)] for f in files],
        "machine_files": {m: (_sha256(Path(m)) if Path(m).is_file() else None)
                          for m in machines},
        "points": [[pt.name, pt.overrides] for pt in points],
    }
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str)
                            .encode()).hexdigest()
    return Spec(p, files, points, swept, list(grid), raw.get("description", ""), plot,
                digest, identity)


def sim_argv(spec: Spec, pt: Point, out: Path) -> list[str]:
    """./grind sim's arguments for pt (quiet), the run folder out."""
    argv = []
    for f in spec.files:
        argv += ["--config", str(f)]
    for k, v in pt.overrides.items():
        argv += ["--set", f"{k}={_render(v)}"]
    return argv + ["--out", str(out), "--quiet"]


# ---- the run folder DIR ----

def _difference(old: dict, new: dict) -> str:
    """The first thing that differs between two identities, said in words."""
    if old.get("format") != new["format"]:
        return f"sweep.json format {old.get('format')} (this tool writes {new['format']})"
    if old.get("config_files") != new["config_files"]:
        return ("the config files or their contents: "
                f"{[Path(f).name for f, _ in old.get('config_files', [])]} then, "
                f"{[Path(f).name for f, _ in new['config_files']]} now")
    if old.get("machine_files") != new["machine_files"]:
        changed = [m for m in set(old.get("machine_files", {})) | set(new["machine_files"])
                   if old.get("machine_files", {}).get(m) != new["machine_files"].get(m)]
        return "a machine file or its contents: " + ", ".join(sorted(changed))
    op, np_ = old.get("points", []), new["points"]
    for i, (a, b) in enumerate(zip(op, np_)):
        if a[1] != b[1]:
            keys = [k for k in set(a[1]) | set(b[1]) if a[1].get(k) != b[1].get(k)]
            k = sorted(keys)[0]
            return (f"point {i + 1} ({a[0]}): {k} was {a[1].get(k, '(not set)')!r}, is now "
                    f"{b[1].get(k, '(not set)')!r}")
        if a[0] != b[0]:
            return f"point {i + 1} was named {a[0]}, is now {b[0]}"
    if len(op) != len(np_):
        return f"{len(op)} points then, {len(np_)} now"
    ob, nb = old.get("defaults_and_config_files", {}), new["defaults_and_config_files"]
    for s in sorted(set(ob) | set(nb)):
        for k in sorted(set(ob.get(s, {})) | set(nb.get(s, {}))):
            if ob.get(s, {}).get(k) != nb.get(s, {}).get(k):
                return (f"the defaults (params/default.toml, the library's effects): {s}.{k} "
                        f"was {ob.get(s, {}).get(k)!r}, is now {nb.get(s, {}).get(k)!r}")
    return "the sweep's description"


def _jsonable(obj: Any) -> Any:
    """obj as JSON holds it (inf and nan as strings: JSON has neither; other values that
    are not JSON as str), so that what sweep.json read back compares equal."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


LOCK = ".sweep.lock"


def check_dir(spec: Spec, out: Path) -> None:
    """DIR must be a new or empty folder, or this spec's earlier sweep (nothing is written
    here).  Raises SpecError saying what differs."""
    from . import outputs
    outputs.check_out(out, adding=True)          # not the root, home, project ...; writable
    if not out.is_dir() or not any(f.name != LOCK for f in out.iterdir()):
        return
    meta = out / "sweep.json"
    if not meta.is_file():
        raise SpecError(f"--out {out}: holds files but no sweep.json: not a sweep's "
                        "folder; name a new folder (or an earlier sweep's)")
    try:
        old = json.loads(meta.read_text())
    except (OSError, ValueError) as e:
        raise SpecError(f"--out {out}: sweep.json cannot be read ({e}); name a new "
                        "folder") from None
    if old.get("hash") != spec.digest:
        raise SpecError(
            f"--out {out} holds a sweep of a different specification ({old.get('spec')}, "
            f"hash {str(old.get('hash'))[:12]}); {spec.path} gives hash {spec.digest[:12]}; "
            f"what differs: {_difference(old.get('identity', {}), _jsonable(spec.identity))}. "
            "A sweep resumes only with the same SPEC and files: name a new --out, or remove "
            "that folder to start again")


def prepare_dir(spec: Spec, out: Path) -> list[str]:
    """Writes sweep.json (a new sweep), removes what a killed run left half made (staging
    folders); returns the names of the finished points."""
    meta = out / "sweep.json"
    out.mkdir(parents=True, exist_ok=True)
    pts = out / "points"
    pts.mkdir(exist_ok=True)
    for d in pts.iterdir():                      # a killed run's staging folders
        if d.name.startswith(".") and (".partial-" in d.name or ".old-" in d.name):
            shutil.rmtree(d, ignore_errors=True)
    if not meta.is_file():
        _write_atomic(meta, json.dumps({
            "libgrind_sweep": FORMAT, "spec": str(spec.path.resolve()), "hash": spec.digest,
            "description": spec.description,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "swept_keys": spec.swept,
            "points": [{"name": pt.name, "values": _jsonable(pt.values),
                        "command": "./grind sim " + " ".join(
                            _quote(a) for a in sim_argv(spec, pt, pts.resolve() / pt.name)[:-1])}
                       for pt in spec.points],
            "identity": _jsonable(spec.identity)}, indent=1) + "\n")
    return [pt.name for pt in spec.points if finished(pts / pt.name)]


def _quote(a: str) -> str:
    import shlex
    return shlex.quote(a)


def finished(d: Path) -> bool:
    """A point's folder is complete: outputs.staged moves it into place whole, with its
    marker and summary.json."""
    from . import outputs
    return (d / outputs.MARKER).is_file() and (d / "summary.json").is_file()


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


class DirLock:
    """One ./grind sweep at a time on a DIR (an flock on DIR/.sweep.lock)."""

    def __init__(self, out: Path):
        import fcntl
        out.mkdir(parents=True, exist_ok=True)
        self.f = open(out / LOCK, "a+")
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.f.seek(0)
            who = self.f.read().strip() or "?"
            self.f.close()
            raise SpecError(f"--out {out}: another ./grind sweep is running on it (pid {who}); "
                            "wait for it or stop it") from None
        self.f.seek(0)
        self.f.truncate()
        self.f.write(f"{os.getpid()}\n")
        self.f.flush()

    def release(self) -> None:
        self.f.close()


# ---- a point, in a worker ----

_ONE_AT_A_TIME = threading.Lock()    # a worker with several threads still runs one point


def run_point(name: str, argv: list[str]) -> dict:
    """Runs one point as ./grind sim with argv (in this worker process); returns
    {"name", "ok", "wall_s"} and, when it failed, "error" with the message."""
    with _ONE_AT_A_TIME:
        t0 = time.perf_counter()
        try:
            from . import cli
            ap = argparse.ArgumentParser(prog="grind", add_help=False)
            sub = ap.add_subparsers(dest="command", required=True)
            cli._sim_parser(sub)
            args = ap.parse_args(["sim", *argv])
            args.func(args)
        except (cfgmod.ConfigError, RuntimeError) as e:   # refusals: their own message
            return {"name": name, "ok": False, "error": str(e),
                    "wall_s": time.perf_counter() - t0}
        except SystemExit as e:                            # argparse: cannot happen
            return {"name": name, "ok": False, "error": f"./grind sim refused its arguments "
                    f"(exit {e.code})", "wall_s": time.perf_counter() - t0}
        except Exception as e:
            return {"name": name, "ok": False, "error": f"{type(e).__name__}: {e}",
                    "wall_s": time.perf_counter() - t0}
        return {"name": name, "ok": True, "wall_s": time.perf_counter() - t0}


# ---- the table and the picture ----

def _figure(summ: dict, path: tuple[str, ...]) -> Any:
    v: Any = summ
    for k in path:
        if not isinstance(v, dict):
            return None
        v = v.get(k)
    return v


def collect(spec: Spec, out: Path, failed: dict[str, str]) -> list[dict]:
    """One row per point: point, status (done, failed, not run), the swept keys' values,
    the figures from its summary.json, error."""
    rows = []
    for pt in spec.points:
        d = out / "points" / pt.name
        row: dict[str, Any] = {"point": pt.name}
        row.update({k: pt.values.get(k, "") for k in spec.swept})
        summ = None
        if finished(d):
            try:
                summ = json.loads((d / "summary.json").read_text())
            except (OSError, ValueError):
                summ = None
        if summ is not None:
            row["status"] = "done"
            row.update({n: _figure(summ, path) for n, path in FIGURES})
            row["error"] = ""
        else:
            row["status"] = "failed" if pt.name in failed else "not run"
            row.update({n: None for n in FIGURE_NAMES})
            row["error"] = failed.get(pt.name, "")
        rows.append(row)
    return rows


def write_table(spec: Spec, out: Path, rows: list[dict], failed: dict[str, str]) -> None:
    cols = ["point", "status", *spec.swept, *FIGURE_NAMES, "error"]
    tmp = out / f".sweep.csv.tmp-{os.getpid()}"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r.get(c) is None else
                            repr(r[c]) if isinstance(r.get(c), float) else r.get(c))
                        for c in cols})
    os.replace(tmp, out / "sweep.csv")
    _write_atomic(out / "failed.json", json.dumps(
        [{"point": pt.name, "values": _jsonable(pt.values), "error": failed[pt.name]}
         for pt in spec.points if pt.name in failed], indent=1) + "\n")


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def picture(spec: Spec, out: Path, rows: list[dict]) -> str | None:
    """sweep.png: spec.plot over the swept keys.  One key: a line (or bars for names).
    Two or more: a heat map over the first two, one panel per value of the others (up to
    12), failed points hatched.  Returns why there is none, or None."""
    target = out / "sweep.png"
    if target.exists():
        target.unlink()
    # the grid's keys are the map's axes, the points' (and further grid keys) its panels
    g = spec.grid_keys
    keys = g[:2] + [k for k in spec.swept if k not in g] + g[2:]
    fig_name = spec.plot
    good = [r for r in rows if r["status"] == "done" and _num(r[fig_name]) is not None]
    if not keys:
        return "nothing is swept"
    if not good:
        return f"no point has a {fig_name}"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    def label(v: Any) -> str:
        if v == "":
            return "(none)"
        if isinstance(v, str) and ("/" in v or v.endswith(".toml")):
            return Path(v).stem
        return format(v, "g") if isinstance(v, float) else str(v)

    def levels(k: str) -> list:
        seen: list = []
        for r in rows:
            if r[k] not in seen:
                seen.append(r[k])
        return seen

    if len(keys) == 1:
        k = keys[0]
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
        xs = levels(k)
        if all(_num(x) is not None for x in xs):
            pts = sorted((_num(r[k]), _num(r[fig_name])) for r in good)
            ax.plot([a for a, _ in pts], [b for _, b in pts], "o-", color="C0")
            for r in rows:
                if r["status"] == "failed":
                    ax.axvline(_num(r[k]), color="C3", ls=":", lw=1)
            ax.set_xlabel(k)
        else:
            names = [label(x) for x in xs]
            vals = [next((_num(r[fig_name]) for r in good if r[k] == x), np.nan) for x in xs]
            ax.bar(range(len(xs)), vals, color="C0")
            ax.set_xticks(range(len(xs)), names, rotation=30, ha="right", fontsize=8)
            ax.set_xlabel(k)
        ax.set_ylabel(fig_name)
        ax.grid(alpha=0.3)
        ax.set_title(f"{fig_name} over {k}" + (" (dotted: failed)" if any(
            r["status"] == "failed" for r in rows) else ""))
        fig.tight_layout()
        fig.savefig(target)
        plt.close(fig)
        return None

    ky, kx, rest = keys[0], keys[1], keys[2:]
    ly, lx = levels(ky), levels(kx)
    panels: list[tuple] = []
    for r in rows:
        t = tuple(r[k] for k in rest)
        if t not in panels:
            panels.append(t)
    if len(panels) > 12:
        return f"{len(panels)} panels (values of {', '.join(rest)}); at most 12 are drawn"
    cells: dict[tuple, dict] = {}
    for r in rows:
        c = (tuple(r[k] for k in rest), ly.index(r[ky]), lx.index(r[kx]))
        if c in cells:
            return "the points are not a grid over the swept keys"
        cells[c] = r
    vals = [_num(r[fig_name]) for r in good]
    vmin, vmax = min(vals), max(vals)
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol + 1.4, 3.4 * nrow + 0.8),
                             dpi=110, squeeze=False, layout="constrained")
    im = None
    for i, t in enumerate(panels):
        ax = axes[i // ncol][i % ncol]
        z = np.full((len(ly), len(lx)), np.nan)
        for (tt, iy, ix), r in cells.items():
            if tt == t and r["status"] == "done" and _num(r[fig_name]) is not None:
                z[iy, ix] = _num(r[fig_name])
        im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", vmin=vmin,
                       vmax=vmax if vmax > vmin else vmin + 1e-12)
        for (tt, iy, ix), r in cells.items():
            if tt != t:
                continue
            if r["status"] == "failed":
                ax.add_patch(plt.Rectangle((ix - 0.5, iy - 0.5), 1, 1, fill=False,
                                           hatch="xx", color="C3", lw=0))
                ax.text(ix, iy, "failed", ha="center", va="center", fontsize=7, color="C3")
            elif not np.isnan(z[iy, ix]) and len(lx) * len(ly) <= 100:
                light = (z[iy, ix] - vmin) > 0.6 * (vmax - vmin)   # viridis is bright there
                ax.text(ix, iy, format(z[iy, ix], ".4g"), ha="center", va="center",
                        fontsize=7, color="k" if light else "w")
        ax.set_xticks(range(len(lx)), [label(v) for v in lx], fontsize=8,
                      rotation=30 if len(lx) > 6 else 0)
        ax.set_yticks(range(len(ly)), [label(v) for v in ly], fontsize=8)
        ax.set_xlabel(kx, fontsize=8)
        ax.set_ylabel(ky, fontsize=8)
        if rest:
            ax.set_title(", ".join(f"{k} {label(v)}" for k, v in zip(rest, t)), fontsize=8)
    for j in range(len(panels), nrow * ncol):
        axes[j // ncol][j % ncol].set_visible(False)
    fig.colorbar(im, ax=axes.ravel().tolist(), label=fig_name)
    fig.suptitle(f"{fig_name} over {ky} and {kx}", fontsize=10)
    fig.savefig(target)
    plt.close(fig)
    return None


# ---- the command ----

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="many ./grind sim runs over a grid or list of config values, on Dask",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Runs every point of SPEC.toml (a grid: the cartesian product of [grid] lists;\n"
            "a list: [[point]] tables, each crossed with the grid; [set] and config files\n"
            "for all; docs/sweep.md) as a ./grind sim run, on Dask distributed, and writes:\n"
            "  DIR/points/NAME/  each point's ./grind sim run folder\n"
            "  DIR/sweep.csv     one row per point: the swept keys, fn_mean_N, ft_mean_N ...,\n"
            "                    surface_sa_um ..., status and the error of a failed point\n"
            "  DIR/failed.json   the failed points with their messages (the others go on)\n"
            "  DIR/sweep.png     the plot figure over the swept keys (heat map or line)\n"
            "  DIR/sweep.json    the points, each with its ./grind sim command, and the hash\n"
            "Every value is checked before anything runs.  Run the same command again to\n"
            "resume an interrupted sweep: finished points are kept, the rest run (failed\n"
            "ones again).  Another SPEC for the same DIR is refused.\n"
            "Exit status: 0 all points done, 1 some failed, 2 a bad SPEC or DIR, 130\n"
            "interrupted."))
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep's specification")
    p.add_argument("--out", required=True, metavar="DIR", help="the sweep's folder")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://HOST:8786) whose workers see the same "
                        "files; default: a local cluster")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="local cluster: worker processes, one thread each (default: cores)")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=cmd_sweep)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def cmd_sweep(args: argparse.Namespace) -> int:
    if args.workers < 0:
        raise SpecError(f"--workers {args.workers}: expected >= 1 (0: one per core)")
    if args.scheduler is not None and args.workers:
        raise SpecError("--workers sizes the local cluster; with --scheduler the cluster's "
                        "own workers run the points")
    spec = load_spec(args.spec)
    out = Path(args.out)
    check_dir(spec, out)                 # before anything is written
    lock = DirLock(out)
    try:
        check_dir(spec, out)             # again, now that no other sweep can change it
        return _run(spec, out, args)
    finally:
        lock.release()


def _say(args, msg: str) -> None:
    if not args.quiet:
        print(msg, file=sys.stderr, flush=True)


def _run(spec: Spec, out: Path, args: argparse.Namespace) -> int:
    done = set(prepare_dir(spec, out))
    todo = [pt for pt in spec.points if pt.name not in done]
    failed: dict[str, str] = {}
    n = len(spec.points)
    t0 = time.perf_counter()
    interrupted = False
    if done:
        _say(args, f"sweep: {len(done)} of {n} points done earlier (kept); {len(todo)} to run")
    if todo:
        interrupted = _execute(spec, out, todo, failed, args)
    wall = time.perf_counter() - t0
    rows = collect(spec, out, failed)
    write_table(spec, out, rows, failed)
    why = picture(spec, out, rows)
    ok = sum(r["status"] == "done" for r in rows)
    if interrupted:
        _say(args, f"sweep: interrupted after {wall:.1f} s: {ok} of {n} points done; the "
                   f"table so far in {out}/sweep.csv; run the same command again to resume")
        return 130
    if failed and ok == 0:
        first = next(pt.name for pt in spec.points if pt.name in failed)
        _say(args, f"sweep: every point failed; the first, {first}: {failed[first]}")
    _say(args, f"sweep: {ok} of {n} points done, {len(failed)} failed, in {wall:.1f} s; "
               f"{out}/sweep.csv" + ("" if why else f", {out}/sweep.png") +
               (f", failures in {out}/failed.json" if failed else "") +
               (f" (no picture: {why})" if why else ""))
    return 1 if failed else 0


def _execute(spec: Spec, out: Path, todo: list[Point], failed: dict[str, str],
             args: argparse.Namespace) -> bool:
    """Runs todo on the cluster; fills failed; returns True when interrupted."""
    import logging
    from distributed import Client, LocalCluster, as_completed
    cluster = client = None
    futs: dict = {}
    bar = None
    try:
        if args.scheduler:
            try:
                client = Client(args.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as e:
                raise SpecError(f"--scheduler {args.scheduler}: cannot reach a Dask scheduler "
                                f"there ({type(e).__name__}: {e})") from None
        else:
            nw = min(args.workers or _cores(), len(todo))
            # the workers' own log (silence_logs) to critical only: a worker's heartbeat
            # to a scheduler that is already closing is logged as an error with a
            # traceback; a point's failure comes back through its future, not the log.
            # The scheduler's HTTP server on any free port (None still means 8787 here,
            # which a second cluster on this machine would find taken, and say so)
            cluster = LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL)
            client = Client(cluster)
        workers = client.scheduler_info().get("workers", {})
        where = args.scheduler or "a local cluster"
        threads = sorted({w.get("nthreads", 1) for w in workers.values()})
        _say(args, f"sweep: {len(todo)} points on {where} ({len(workers)} workers"
                   + (f"; {'/'.join(map(str, threads))} threads each: a worker runs one point at a time, start "
                      "workers with --nthreads 1 --nworkers N" if threads and max(threads) > 1
                      else "") + ")")
        if args.scheduler:
            _probe_workers(client, args.scheduler)
        pts = out.resolve() / "points"          # the workers' current folder may differ
        for pt in todo:
            argv = sim_argv(spec, pt, pts / pt.name)
            f = client.submit(_TASKS["run_point_task"], pt.name, argv, key=f"sweep_point-{spec.digest[:8]}-"
                              f"{pt.name}", pure=False)
            futs[f] = pt
        from tqdm import tqdm
        total = len(spec.points)
        tty = sys.stderr.isatty() and not args.quiet
        bar = tqdm(total=total, initial=total - len(todo), unit="point", desc="sweep",
                   file=sys.stderr, disable=not tty)
        k = total - len(todo)
        for fut in as_completed(futs):
            pt = futs[fut]
            try:
                r = fut.result()
            except Exception as e:   # the worker died (a crash in the library?) ...
                r = {"name": pt.name, "ok": False, "error": f"{type(e).__name__}: {e}"}
            if r["ok"] and not finished(pts / pt.name):
                r = {"name": pt.name, "ok": False, "error": (
                    f"the worker reports the point done, but {pts / pt.name} is not here: "
                    "DIR must be on a file system the workers and this machine share")}
            k += 1
            if not r["ok"]:
                failed[pt.name] = " ".join(str(r["error"]).split())   # one line
                msg = f"sweep: [{k}/{total}] {pt.name} failed: {failed[pt.name]}"
                if tty:
                    bar.write(msg, file=sys.stderr)
                else:
                    _say(args, msg)
            elif not tty:
                _say(args, f"sweep: [{k}/{total}] {pt.name} done in {r['wall_s']:.1f} s")
            bar.update(1)
            bar.set_postfix_str(pt.name[-40:], refresh=False)
        return False
    except KeyboardInterrupt:
        for f in futs:
            f.cancel()
        return True
    finally:
        if bar is not None:
            bar.close()
        # what the cluster says while it is taken down (streams closed under a running
        # task, a worker killed) is not the sweep's business: the table says what ran
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        try:
            if client is not None:
                client.close(timeout=10)
        finally:
            if cluster is not None:
                cluster.close(timeout=10)


# What the cluster is sent: small functions pickled by value (made here in a namespace of
# their own, which cloudpickle cannot import), that import grindtools only when they run on
# a worker, so that the scheduler (which unpickles the tasks) needs dask and nothing else.
_TASKS: dict[str, Any] = {"__name__": "grindtools_sweep_task"}
exec(compile("""
def run_point_task(name, argv):
    from grindtools import sweep
    return sweep.run_point(name, argv)

def can_import_grindtools():
    import importlib.util
    try:
        return True if importlib.util.find_spec("grindtools.sweep") else "no grindtools.sweep"
    except ImportError as e:
        return repr(e)
""", "<grindtools.sweep tasks>", "exec"), _TASKS)


def _probe_workers(client, address: str) -> None:
    """Every worker of the cluster must import grindtools (the same tools, PYTHONPATH)."""
    res = client.run(_TASKS["can_import_grindtools"], on_error="return")
    bad = {w: r for w, r in res.items() if r is not True}
    if bad:
        w, r = next(iter(bad.items()))
        raise SpecError(f"--scheduler {address}: worker {w} cannot run grindtools ({r}); start "
                        "the workers with this checkout's tools on their path: "
                        "PYTHONPATH=<repo>/tools <repo>/.venv/bin/dask worker ... "
                        "(docs/sweep.md)")
