"""./grind gap-make: a dataset in the measured format (docs/gapdata.md) with one effect (or
none), made with this project's simulator and the measurement chain of chain.measure.

  1. meta.json is written first, in the shared datasets' schema: the operating point and
     passes asked for, the paper's wheel, workpiece and nominal model (as in
     the measured datasets of docs/gapdata.md), the sampling chain (record rate 2, 2.5 or 5 kHz drawn from
     the seed unless --rate-hz; the FIR of 20 x decimation + 1 taps, Hamming, cut-off at
     the record's Nyquist frequency, zero delay);
  2. grindtools.gap.model.simulate(meta, effects={NAME: {KEY: VALUE}} ({} for "none"),
     grit={"sigma": s, "tau_s": 2e-4, "seed": n}, return_stroke_s=R + 2 x 0.25 s) gives
     each pass's force at the simulator's step (t_s on its campaign clock, y_mm, fn_N,
     ft_N; grit and return_stroke_s as far as its signature takes them: sim_arguments);
  3. each pass record spans the contact plus 0.25 s of air on either side (the wheel's
     half chord at the infeed plus the travel in 0.25 s, as the shared records), the force
     zero where the simulation has none (air), and goes through chain.measure: white noise
     (2-3 % of the mean force per channel), a linear drift (the same rate in every pass)
     with an offset drawn per pass (the amplifier reset at each record's start), the FIR and
     decimation, and EMI spikes in some records;
  4. the passes are put on the datasets' clock: pass 1 starts at t = 0, pass k+1 one sample
     plus --return-stroke-s after pass k ends (each pass's shift from the simulator's clock
     is in the label);
  5. measured.csv and meta.json are written into --out (staged: nothing is left half
     written), after dataset.read has accepted them, and the key of the dataset (effect,
     parameters, what was drawn) is merged into the labels file (--labels, default
     DIR/labels.json; the shared labels.json's schema).  A tool under test must never read it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import config as cfgmod
from . import chain, dataset

GENERATOR = "grindtools.gap.make"
AIR_S = 0.25
RATES_HZ = (2000.0, 2500.0, 5000.0)
GRIT_TAU_S = 2e-4

# The paper's set-up, as the shared datasets' meta.json state it.
WHEEL = {"diameter_mm": 400.0, "width_mm": 57.0, "bore_mm": 127.0, "mass_kg": 12.0,
         "spec": "Al2O3, resin bond, 7A36IBJ15", "grinding": "up (conventional)"}
WORKPIECE = {"length_y_mm": 260.0, "width_mm": 210.0, "height_mm": 40.0,
             "material": "Fe510 low-carbon steel", "ground_strip_width_mm": 57.0,
             "y_range_mm": [0.0, 260.0]}
NOMINAL_MODEL = {
    "K_J_per_mm3": 25.99, "n": 0.11569, "mu_Fn_over_Ft": 1.8572,
    "force_law": "Fn = K*b*(Vw*a/Vs)^(1-n) in steady state (eq 13, h in mm), Ft = Fn/mu",
    "machine_static_stiffness_N_per_um": 30.0,
    "machine_modes": {
        "radial": {"f_Hz": 100.0, "zeta": 0.05, "k_N_per_um": 30.0},
        "tangential": {"f_Hz": 100.0, "zeta": 0.05, "k_N_per_um": 30.0},
        "note": "frequencies and damping assumed (the paper gives only the static stiffness)"},
    "contact_stiffness_N_per_um": 200.0,
    "contact_model": "one spring in series with the machine",
    "wheel_unbalance_um": 0.0,
}


class MakeError(cfgmod.ConfigError):
    """The dataset cannot be made as asked; the message says why (exit status 2)."""


def build_meta(name: str, infeed_mm: float, table_speed_m_per_min: float, wheel_rpm: float,
               passes: int, return_stroke_s: float | None, spec: chain.MeasureSpec) -> dict:
    """meta.json of a made dataset, in the shared datasets' schema."""
    L = WORKPIECE["length_y_mm"]
    return {
        "dataset": name,
        "operating_point": {"infeed_mm": float(infeed_mm),
                            "table_speed_m_per_min": float(table_speed_m_per_min),
                            "wheel_rpm": float(wheel_rpm)},
        "passes": {
            "n_passes": int(passes),
            "direction": "+y (wheel centre moves along +y relative to the work)",
            "infeed": "nominal infeed per pass; the Z axis of pass k is at k*infeed_mm below "
                      "the initial surface; pass k grinds the surface left by pass k-1",
            "initial_surface": "flat, ground to spark-out before pass 1",
            "return_stroke_s": None if passes == 1 else float(return_stroke_s),
        },
        "wheel": dict(WHEEL),
        "workpiece": {**WORKPIECE, "y_range_mm": list(WORKPIECE["y_range_mm"])},
        "nominal_model": json.loads(json.dumps(NOMINAL_MODEL)),
        "sampling": spec.sampling_meta(AIR_S),
        "columns": {c: t.format(L=L) for c, t in dataset.COLUMN_TEXT.items()},
    }


def _field(rec: Any, name: str) -> np.ndarray:
    v = rec[name] if isinstance(rec, dict) else getattr(rec, name)
    return np.asarray(v, float)


def _sim_passes(recs: Any, n: int) -> list[dict[str, np.ndarray]]:
    """simulate()'s per-pass records, checked: n passes, each with t_s, y_mm, fn_N, ft_N of
    one length, t rising, everything finite."""
    recs = list(recs)
    if len(recs) != n:
        raise MakeError(f"model.simulate returned {len(recs)} passes, {n} were asked for")
    out = []
    for k, r in enumerate(recs, 1):
        try:
            d = {c: _field(r, c) for c in ("t_s", "y_mm", "fn_N", "ft_N")}
        except (KeyError, AttributeError, TypeError, ValueError) as e:
            raise MakeError(f"model.simulate pass {k}: no usable t_s, y_mm, fn_N, ft_N ({e})") from None
        m = len(d["t_s"])
        if m < 2 or any(len(v) != m for v in d.values()):
            raise MakeError(f"model.simulate pass {k}: series of different lengths or fewer than 2 "
                            "samples")
        if not all(np.all(np.isfinite(v)) for v in d.values()) or np.any(np.diff(d["t_s"]) <= 0):
            raise MakeError(f"model.simulate pass {k}: a value is not finite or t_s does not rise")
        out.append(d)
    return out


def _mean_forces(sims: list[dict], meta: dict) -> tuple[float, float]:
    """The median simulated forces where the whole contact arc is on the workpiece (the
    middle of it: 10 % to 90 % of the length), over every pass."""
    L = meta["workpiece"]["length_y_mm"]
    fn, ft = [], []
    for d in sims:
        sel = (d["y_mm"] > 0.1 * L) & (d["y_mm"] < 0.9 * L)
        fn.append(d["fn_N"][sel])
        ft.append(d["ft_N"][sel])
    fn, ft = np.concatenate(fn), np.concatenate(ft)
    if len(fn) == 0 or not np.median(fn) > 0:
        raise MakeError("the simulation has no force in the middle of the workpiece "
                        "(y between 10 % and 90 % of its length): no contact")
    return float(np.median(fn)), float(np.median(ft))


def parse_params(items: list[str]) -> dict[str, Any]:
    """KEY=VALUE items: a number where the value reads as one, else the text."""
    out: dict[str, Any] = {}
    for it in items or []:
        key, eq, val = it.partition("=")
        key, val = key.strip(), val.strip()
        if not eq or not key or not val:
            raise MakeError(f"--param {it!r}: expected KEY=VALUE")
        try:
            out[key] = float(val)
        except ValueError:
            out[key] = val
    return out


def default_simulate() -> Callable:
    try:
        from . import model
    except ImportError as e:
        raise MakeError(f"grindtools.gap.model cannot be imported ({e}): the simulator side "
                        "of the gap workflow is not there yet") from None
    if not hasattr(model, "simulate"):
        raise MakeError("grindtools.gap.model has no simulate(meta, effects, grit)")
    return model.simulate


def sim_arguments(sim: Callable, grit: dict, meta: dict) -> dict[str, Any]:
    """The keyword arguments for simulate beyond meta and effects, as far as its signature
    takes them: grit (refused with a clear message when it takes none and sigma > 0), and
    the return stroke the simulation needs for the records' clock, return_stroke_s: the
    time from one stroke's last step to the next's first, R + 2 x AIR_S (a record's air
    on either side of the contact is on the workpiece-free ends of the simulated stroke
    too, within the few millimetres of the strokes' overrun)."""
    import inspect
    try:
        params = inspect.signature(sim).parameters
    except (TypeError, ValueError):
        params = {}
    takes = lambda name: name in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    kw: dict[str, Any] = {}
    if grit["sigma"] > 0:
        if not takes("grit"):
            raise MakeError("model.simulate takes no grit yet (the grit noise is not in this "
                            "build): --grit-sigma 0 makes the dataset without it")
        kw["grit"] = grit
    rs = meta["passes"]["return_stroke_s"]
    if rs is not None and takes("return_stroke_s"):
        kw["return_stroke_s"] = float(rs) + 2 * AIR_S
    return kw


def make(out: Path, effect: str, params: dict[str, Any], *, infeed_mm: float,
         table_speed_m_per_min: float, wheel_rpm: float, passes: int = 1,
         return_stroke_s: float | None = 2.0, seed: int = 1, rate_hz: float | None = None,
         grit_sigma: float | None = None, noise_pct: float | None = None,
         spikes: int | None = None, labels: Path | None = None,
         simulate: Callable | None = None) -> dict:
    """Makes the dataset folder out (measured.csv, meta.json) and merges its key into the
    labels file; returns the key.  What is not given is drawn from seed: the record rate,
    the grit's sigma (6-10 %), the noise (2-3 % of the mean force), the drift rates
    (uniform within +-1 N/s per channel), the offsets (sd 0.5 N), the spikes (none in 3 of
    4 datasets, else 2-6)."""
    from .. import outputs
    out = Path(out)
    effect = effect.strip()
    if not effect:
        raise MakeError("--effect: a name is needed (\"none\" for no effect)")
    for name, v in (("--infeed-mm", infeed_mm), ("--table-speed-m-per-min", table_speed_m_per_min),
                    ("--wheel-rpm", wheel_rpm)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise MakeError(f"{name} {v!r}: expected a number > 0")
    if int(passes) < 1:
        raise MakeError(f"--passes {passes}: expected an integer >= 1")
    if passes > 1 and not (return_stroke_s is not None and math.isfinite(return_stroke_s)
                           and return_stroke_s >= 0):
        raise MakeError(f"--return-stroke-s {return_stroke_s!r}: expected a number >= 0 for "
                        f"{passes} passes")
    if out.exists() and not out.is_dir():
        raise MakeError(f"--out {out}: exists and is not a folder")
    rng = np.random.default_rng(int(seed))
    rate = float(rate_hz) if rate_hz is not None else float(rng.choice(RATES_HZ))
    if rate not in RATES_HZ and 10000.0 / rate != round(10000.0 / rate):
        raise MakeError(f"--rate-hz {rate:g}: the 10 kHz DAQ decimated by a whole number "
                        "(2000, 2500 and 5000 Hz as the shared datasets)")
    sigma = float(grit_sigma) if grit_sigma is not None else float(rng.uniform(0.06, 0.10))
    grit_seed = int(rng.integers(0, 2**31 - 1))
    pct = float(noise_pct) if noise_pct is not None else float(rng.uniform(2.0, 3.0))
    drift = rng.uniform(-1.0, 1.0, 2)
    n_spikes = int(spikes) if spikes is not None else (
        int(rng.integers(2, 7)) if rng.uniform() < 0.25 else 0)
    name = out.name
    spec = chain.MeasureSpec(rate_hz=rate, drift_rate_N_per_s=drift.tolist(),
                             offset_sd_N=0.5)
    meta = build_meta(name, infeed_mm, table_speed_m_per_min, wheel_rpm, int(passes),
                      return_stroke_s, spec)
    effects = {} if effect == "none" else {effect: dict(params)}
    grit = {"sigma": sigma, "tau_s": GRIT_TAU_S, "seed": grit_seed}
    sim = simulate or default_simulate()
    kw = sim_arguments(sim, grit, meta)
    try:
        recs = sim(meta, effects=effects, **kw)
    except (ValueError, RuntimeError) as e:       # the simulator refused the effect or values
        raise MakeError(f"model.simulate: {e}") from None
    sims = _sim_passes(recs, int(passes))
    mean_fn, mean_ft = _mean_forces(sims, meta)
    spec.noise_sd_N = [pct / 100 * mean_fn, pct / 100 * mean_ft]
    D = meta["wheel"]["diameter_mm"]
    v = table_speed_m_per_min * 1000 / 60
    L = meta["workpiece"]["length_y_mm"]
    hc = dataset.half_chord_mm(D, infeed_mm)
    y_start, y_end = -hc - v * AIR_S, L + hc + v * AIR_S
    per_pass_spikes = np.bincount(rng.integers(0, int(passes), n_spikes),
                                  minlength=int(passes)) if n_spikes else np.zeros(int(passes), int)
    rows, offsets, shifts, spikes_out = [], [], [], []
    t_next = 0.0
    for k, d in enumerate(sims, 1):
        t, y = d["t_s"], d["y_mm"]
        f = np.column_stack([d["fn_N"], d["ft_N"]])
        big = float(np.max(np.abs(f[:, 0])))
        if big > 0 and max(abs(f[0, 0]), abs(f[-1, 0])) > 0.01 * big:
            raise MakeError(f"model.simulate pass {k}: the force at the simulation's first or "
                            "last sample is not zero: the pass must start and end clear of the "
                            "workpiece")
        slope = float(np.polyfit(t - t[0], y, 1)[0])
        if not abs(slope / v - 1) < 0.01:
            raise MakeError(f"model.simulate pass {k}: y moves at {slope:.6g} mm/s, the table "
                            f"speed is {v:.6g} mm/s")
        # the simulator's clock at y: t(y) = t0 + (y - y0)/v
        t_at = lambda yy: float(t[0] + (yy - y[0]) / v)
        t0, t1 = t_at(y_start), t_at(y_end)
        dt = float(np.median(np.diff(t)))
        ts, fs = [t], [f]
        if t0 < t[0] - 0.5 * dt:
            ts.insert(0, np.array([t0, t[0] - dt]))
            fs.insert(0, np.zeros((2, 2)))
        if t1 > t[-1] + 0.5 * dt:
            ts.append(np.array([t[-1] + dt, t1]))
            fs.append(np.zeros((2, 2)))
        ta, fa = np.concatenate(ts), np.concatenate(fs)
        keep = (ta >= t0 - 1e-12) & (ta <= t1 + 1e-12)
        ta, fa = ta[keep], fa[keep]
        if ta[0] > t0 + 1e-9:                     # a simulated record starting inside air
            ta, fa = np.concatenate([[t0], ta]), np.concatenate([fa[:1], fa])
        spec.spikes = int(per_pass_spikes[k - 1])
        truth: dict = {}
        tr, fr = chain.measure(ta, fa, spec, rng, truth)
        shift = t_next - float(tr[0])
        shifts.append(shift)
        yr = y_start + v * (tr - tr[0])
        rows.append(np.column_stack([tr + shift, yr, fr, np.full(len(tr), k)]))
        offsets.append(truth["offset_N"][0])
        for s in truth["spikes"]:
            spikes_out.append({"t_s": round(s["t_s"] + shift, 6), "samples": s["samples"],
                               "fn_N": round(s["size_N"][0], 2), "ft_N": round(s["size_N"][1], 2)})
        t_next = float(tr[-1] + shift) + 1.0 / rate + (return_stroke_s or 0.0)
    table = np.vstack(rows)
    # the simulator's time between leaving the work in one pass and touching it in the next
    cut = [d["t_s"][d["fn_N"] > 1e-3 * max(1.0, float(np.max(d["fn_N"])))] for d in sims]
    sim_gaps = [float(b[0] - a[-1]) for a, b in zip(cut[:-1], cut[1:]) if len(a) and len(b)]
    spread = (max(shifts) - min(shifts)) if shifts else 0.0
    warnings = []
    if spread > 0.05:
        warnings.append(
            f"the simulated passes are not spaced as the dataset's clock says: their shifts "
            f"onto it differ by {spread:.3g} s (the simulator's contact gaps "
            + ", ".join(f"{g:.3g}" for g in sim_gaps) + f" s, the dataset's "
            f"{(return_stroke_s or 0) + 2 * AIR_S:.3g} s): what evolves between passes "
            "(thermal growth, droop) recovered for the simulator's gaps")
    entry = {
        "name": name, "effect": effect, "params": dict(params),
        "operating_point": {"a": float(infeed_mm), "Vw": float(table_speed_m_per_min),
                            "rpm": float(wheel_rpm)},
        "n_passes": int(passes), "return_stroke_s": meta["passes"]["return_stroke_s"],
        "reality": {"grit_sigma": sigma, "grit_tau_s": GRIT_TAU_S, "grit_seed": grit_seed},
        "mean_fn_N": round(mean_fn, 3), "mean_ft_N": round(mean_ft, 3),
        "artefacts": {
            "rate_Hz": rate, "noise_pct_of_mean": round(pct, 3),
            "noise_sd_N": {"fn": round(spec.noise_sd_N[0], 4), "ft": round(spec.noise_sd_N[1], 4)},
            "drift": {ch: {"offset_N": [round(o[i], 4) for o in offsets],
                           "rate_N_per_s": float(drift[i])} for i, ch in enumerate(("fn", "ft"))},
            "spikes": sorted(spikes_out, key=lambda s: s["t_s"]),
        },
        "clock_shift_s": [round(s, 9) for s in shifts],
        "sim_contact_gaps_s": [round(g, 6) for g in sim_gaps],
        "warnings": warnings,
        "seed": int(seed), "generator": GENERATOR,
    }

    def write(tmp: Path) -> None:
        with (tmp / "measured.csv").open("w", encoding="utf-8") as fh:
            fh.write("t_s,y_mm,fn_N,ft_N,pass\n")
            np.savetxt(fh, table, fmt=["%.6f", "%.4f", "%.3f", "%.3f", "%d"], delimiter=",")
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
        try:
            dataset.read(tmp)          # what a user will read must be readable
        except dataset.DatasetError as e:
            raise MakeError(f"the dataset made does not read back: {e}") from None

    outputs.staged(out, write, owns=("measured.csv", "meta.json"))
    write_label(Path(labels) if labels else out / "labels.json", entry)
    return entry


def write_label(path: Path, entry: dict) -> None:
    """Merges entry into the labels file at path (created in the shared labels.json's
    schema: {"generator", "datasets": {name: entry}})."""
    doc: dict = {"generator": GENERATOR, "datasets": {}}
    if path.exists():
        try:
            doc = dataset.read_json(path)
        except dataset.DatasetError as e:
            raise MakeError(f"--labels: {e}") from None
        if not isinstance(doc.get("datasets"), dict):
            raise MakeError(f"--labels {path}: no \"datasets\" object in it: not a labels file")
    doc["datasets"][entry["name"]] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)


# ---- ./grind gap-make ------------------------------------------------------------------------

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gap-make", help="make a dataset in the measured format with one effect (docs/gapdata.md)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Simulate the passes asked for with one effect (or --effect none) and the grit\n"
            "noise of a real process (grindtools.gap.model.simulate), record them through\n"
            "the measurement chain of the shared datasets (10 kHz DAQ, white noise, an\n"
            "amplifier drift reset at each pass with an offset, a zero-delay FIR and\n"
            "decimation, EMI spikes in some records) and write DIR/measured.csv and\n"
            "DIR/meta.json in the measured-dataset format (docs/gapdata.md), plus the dataset's key\n"
            "(effect, parameters, what was drawn) into --labels (default DIR/labels.json).\n"
            "What is not given is drawn from --seed."))
    p.add_argument("--effect", required=True, metavar="NAME",
                   help="the hidden effect (as model.simulate names it), or none")
    p.add_argument("--param", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="the effect's parameters (repeatable)")
    p.add_argument("--infeed-mm", type=float, required=True, metavar="A")
    p.add_argument("--table-speed-m-per-min", type=float, required=True, metavar="VW")
    p.add_argument("--wheel-rpm", type=float, required=True, metavar="RPM")
    p.add_argument("--passes", type=int, default=1, metavar="N", help="passes (default 1)")
    p.add_argument("--return-stroke-s", type=float, default=2.0, metavar="S",
                   help="time between one pass record's end and the next's start (default 2)")
    p.add_argument("--seed", type=int, default=1, metavar="N", help="random seed (default 1)")
    p.add_argument("--out", required=True, metavar="DIR", help="the dataset folder")
    p.add_argument("--rate-hz", type=float, choices=RATES_HZ, metavar="HZ",
                   help="record rate 2000, 2500 or 5000 (default: drawn)")
    p.add_argument("--grit-sigma", type=float, metavar="S",
                   help="grit noise, relative RMS of the specific energy (default: 0.06-0.10)")
    p.add_argument("--noise-pct", type=float, metavar="P",
                   help="white noise, %% of each channel's mean force (default: 2-3)")
    p.add_argument("--spikes", type=int, metavar="N", help="EMI spikes (default: drawn)")
    p.add_argument("--labels", metavar="FILE",
                   help="labels file to merge the key into (default DIR/labels.json)")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=cmd_gap_make)


def cmd_gap_make(args: argparse.Namespace) -> int:
    entry = make(Path(args.out), args.effect, parse_params(args.param),
                 infeed_mm=args.infeed_mm, table_speed_m_per_min=args.table_speed_m_per_min,
                 wheel_rpm=args.wheel_rpm, passes=args.passes,
                 return_stroke_s=args.return_stroke_s, seed=args.seed, rate_hz=args.rate_hz,
                 grit_sigma=args.grit_sigma, noise_pct=args.noise_pct, spikes=args.spikes,
                 labels=Path(args.labels) if args.labels else None)
    for w in entry["warnings"]:
        print(f"gap-make: warning: {w}", file=sys.stderr)
    if not args.quiet:
        a = entry["artefacts"]
        print(f"gap-make: {args.out}/ ({entry['n_passes']} pass{'es' if entry['n_passes'] > 1 else ''}, "
              f"{a['rate_Hz']:g} Hz, effect {entry['effect']}, {len(a['spikes'])} spikes); key in "
              f"{args.labels or Path(args.out) / 'labels.json'}", file=sys.stderr)
    return 0
