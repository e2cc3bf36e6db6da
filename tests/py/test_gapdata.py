"""The data side of the model-gap workflow (tools/grindtools/gap: dataset.py, chain.py,
make.py; docs/gapdata.md): reading the shared datasets, sim run folders and LCM logs; the
measurement chain against closed forms and synthetic data whose truth the test sets; every
bad input refused with the file, the pass and the problem named."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from conftest import ROOT, cosim_env, cosim_marks, grind_cli

from grindtools.gap import chain, dataset, make
from grindtools.gap.dataset import Dataset, DatasetError, PassRecord


def _shared_dir() -> Path | None:
    cands = [Path(os.environ["GAPDATA_DIR"])] if os.environ.get("GAPDATA_DIR") else []
    cands += [ROOT.parent / "shared" / "gapdata", Path("/work/shared/gapdata")]
    for c in cands:
        if (c / "ds01" / "meta.json").is_file():
            return c
    return None


SHARED = _shared_dir()
needs_shared = pytest.mark.skipif(SHARED is None, reason="the shared gapdata datasets are not "
                                  "here (set GAPDATA_DIR)")
SHARED_NAMES = [f"ds{i:02d}" for i in range(1, 9)]
LIB_BUILT = (Path(os.environ.get("GRIND_BUILD", ROOT / "build")) / "libgrind" / "libgrind.so").exists()
needs_lib = pytest.mark.skipif(not LIB_BUILT, reason="libgrind is not built")

# ---- a synthetic dataset whose truth the test sets ------------------------------------------

D_MM, B_MM, MU = 400.0, 57.0, 1.8572


def synth_meta(n_passes=2, rate=5000.0, L=60.0, speed=10.0, infeed=0.01, air_s=0.1,
               return_s: float | None = 0.5) -> dict:
    dec = int(round(10000 / rate))
    return {
        "dataset": "synthetic",
        "operating_point": {"infeed_mm": infeed, "table_speed_m_per_min": speed,
                            "wheel_rpm": 1322.0},
        "passes": {"n_passes": n_passes, "direction": "+y", "return_stroke_s": return_s},
        "wheel": {"diameter_mm": D_MM, "width_mm": B_MM},
        "workpiece": {"length_y_mm": L, "y_range_mm": [0.0, L]},
        "nominal_model": {"K_J_per_mm3": 25.99, "n": 0.11569, "mu_Fn_over_Ft": MU,
                          "contact_stiffness_N_per_um": 200.0,
                          "machine_static_stiffness_N_per_um": 30.0},
        "sampling": {"rate_Hz": rate, "daq_rate_Hz": 10000.0, "decimation": dec,
                     "anti_alias": f"linear-phase FIR ({20 * dec + 1} taps, Hamming, cut-off "
                                   f"{rate / 2:g} Hz), zero delay",
                     "air_before_after_pass_s": air_s},
        "columns": {c: t.format(L=L) for c, t in dataset.COLUMN_TEXT.items()},
    }


def synth_clean_force(meta: dict, y: np.ndarray, F0: float = 150.0) -> np.ndarray:
    """A force that rises over the contact arc at entry and falls at exit: the true force
    on the workpiece, zero in the air."""
    a, L = meta["operating_point"]["infeed_mm"], meta["workpiece"]["length_y_mm"]
    hc = math.sqrt(a * (D_MM - a))
    return F0 * np.clip(np.minimum((y + hc) / (2 * hc), (L + hc - y) / (2 * hc)), 0, 1)


def synth_passes(meta: dict, rng, noise=(2.0, 1.0), offsets=None, rates=(0.6, -0.4),
                 F0=150.0, spikes=()) -> tuple[list[PassRecord], dict]:
    """Pass records on the datasets' layout (air_s of air beyond the half chord on each
    side, return strokes between records), white noise of sd noise per channel, each
    pass's offset (offsets[k][ch], drawn N(0, 1) if None) and the drift rates; spikes:
    (pass, sample index, samples, size fn) added to both channels (ft at 0.6 x)."""
    rate, v = meta["sampling"]["rate_Hz"], meta["operating_point"]["table_speed_m_per_min"] * 1000 / 60
    a, L = meta["operating_point"]["infeed_mm"], meta["workpiece"]["length_y_mm"]
    air = meta["sampling"]["air_before_after_pass_s"]
    hc = math.sqrt(a * (D_MM - a))
    y0, y1 = -hc - v * air, L + hc + v * air
    n = int((y1 - y0) / v * rate) + 1
    truth = {"offset": [], "rate": list(rates), "spikes": []}
    passes, t_start = [], 0.0
    for k in range(1, meta["passes"]["n_passes"] + 1):
        j = np.arange(n)
        t = t_start + j / rate
        y = y0 + v * j / rate
        f = synth_clean_force(meta, y, F0)
        off = (offsets[k - 1] if offsets is not None else rng.normal(0, 1, 2))
        truth["offset"].append(list(off))
        chans = []
        for c, (base, sd) in enumerate(((f, noise[0]), (f / MU, noise[1]))):
            chans.append(base + off[c] + rates[c] * (t - t[0]) + rng.normal(0, sd, n))
        for (p, i, w, size) in spikes:
            if p == k:
                chans[0][i:i + w] += size
                chans[1][i:i + w] += 0.6 * size
                truth["spikes"].append((k, float(t[i]), w, size))
        passes.append(PassRecord(k, t, y, chans[0], chans[1], -k * a))
        t_start = t[-1] + 1 / rate + (meta["passes"]["return_stroke_s"] or 0.0)
    return passes, truth


def synth_dataset(meta: dict, passes: list[PassRecord]) -> Dataset:
    return Dataset(Path("synthetic"), "synthetic", "measured", meta,
                   meta["sampling"]["rate_Hz"], passes)


def write_folder(folder: Path, meta: dict, passes: list[PassRecord]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rows = np.vstack([np.column_stack([p.t_s, p.y_mm, p.fn_N, p.ft_N, np.full(len(p.t_s), p.index)])
                      for p in passes])
    with (folder / "measured.csv").open("w") as f:
        f.write("t_s,y_mm,fn_N,ft_N,pass\n")
        np.savetxt(f, rows, fmt=["%.6f", "%.4f", "%.3f", "%.3f", "%d"], delimiter=",")
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    return folder


# ---- the shared datasets ---------------------------------------------------------------------

@needs_shared
@pytest.mark.parametrize("name", SHARED_NAMES)
def test_reads_each_shared_dataset(name):
    ds = dataset.read(SHARED / name)
    meta = json.loads((SHARED / name / "meta.json").read_text())
    assert ds.kind == "measured" and ds.name == name and ds.meta == meta
    assert [p.index for p in ds.passes] == list(range(1, meta["passes"]["n_passes"] + 1))
    assert ds.rate_hz == meta["sampling"]["rate_Hz"]
    rows = sum(len(p.t_s) for p in ds.passes)
    with (SHARED / name / "measured.csv").open() as f:
        assert rows == sum(1 for _ in f) - 1
    a = meta["operating_point"]["infeed_mm"]
    assert [p.z_mm for p in ds.passes] == pytest.approx([-k * a for k in range(1, len(ds.passes) + 1)])
    for p in ds.passes:
        assert np.all(np.diff(p.t_s) > 0) and np.all(np.diff(p.y_mm) > 0)


@needs_shared
def test_clean_on_the_shared_datasets_scored_against_their_labels():
    """labels.json only scores here: the spikes clean finds are exactly the labelled ones
    (ds02's five, none anywhere else), and the offsets and drift rates lie within 4
    standard errors of the labelled ones, their z-scores spread as N(0, 1) would."""
    labels = json.loads((SHARED / "labels.json").read_text())["datasets"]
    z = []
    for name in SHARED_NAMES:
        ds = dataset.read(SHARED / name)
        lab = labels[name]["artefacts"]
        found = []
        for cp in chain.clean(ds):
            for ch in ("fn", "ft"):
                r = cp.channel(ch)
                truth = lab["drift"][ch]
                z.append((r.offset_N - truth["offset_N"][cp.index - 1]) / r.offset_se_N)
                z.append((r.rate_N_per_s - truth["rate_N_per_s"]) / r.rate_se_N_per_s)
                if ch == "fn":
                    found += [(round(s.t_s, 4), s.samples) for s in r.spikes]
                assert r.noise_sd_N == pytest.approx(lab["noise_sd_N"][ch], rel=0.15)
        want = sorted((round(s["t_s"], 4), s["samples"]) for s in lab["spikes"])
        assert sorted(found) == want, name
    z = np.array(z)
    assert np.max(np.abs(z)) < 4
    assert 0.75 < np.std(z) < 1.3


# ---- chain.clean on synthetic data ------------------------------------------------------------

def test_drift_and_offset_within_their_standard_errors():
    """Known offsets and rates, white noise: every estimate within 4 standard errors, and
    over 60 draws the z-scores have unit spread (the errors are honest, not just wide)."""
    meta = synth_meta()
    rng = np.random.default_rng(11)
    z = {"offset": [], "rate": []}
    for _ in range(60):
        rates = tuple(rng.uniform(-1, 1, 2))
        passes, truth = synth_passes(meta, rng, rates=rates)
        for cp in chain.clean(synth_dataset(meta, passes)):
            for c, ch in enumerate(("fn", "ft")):
                r = cp.channel(ch)
                z["offset"].append((r.offset_N - truth["offset"][cp.index - 1][c]) / r.offset_se_N)
                z["rate"].append((r.rate_N_per_s - truth["rate"][c]) / r.rate_se_N_per_s)
    for key, v in z.items():
        v = np.array(v)
        assert np.max(np.abs(v)) < 4.5, key
        assert abs(np.mean(v)) < 0.25, key
        assert 0.8 < np.std(v) < 1.2, key


def test_clean_removes_the_drift_and_keeps_the_force():
    meta = synth_meta()
    rng = np.random.default_rng(5)
    passes, truth = synth_passes(meta, rng, noise=(2.0, 1.0), offsets=[(3.0, -2.0), (-1.5, 0.5)],
                                 rates=(1.0, -0.8))
    for cp, p in zip(chain.clean(synth_dataset(meta, passes)), passes):
        true = synth_clean_force(meta, p.y_mm)
        # what is left is the noise only: no trend, no offset
        res = cp.fn_N - true
        assert abs(res.mean()) < 4 * 2.0 / math.sqrt(len(res)) + 3 * cp.fn.offset_se_N
        assert np.polyfit(cp.t_s - cp.t_s[0], res, 1)[0] == pytest.approx(0, abs=4 * cp.fn.rate_se_N_per_s)
        # ~840 air samples: the robust sd's relative standard error is 1.17/sqrt(n) = 4 %
        assert cp.fn.noise_sd_N == pytest.approx(2.0, rel=0.14)
        assert cp.ft.noise_sd_N == pytest.approx(1.0, rel=0.14)
        # the masks: air where the true force is zero by a margin, contact where it is not
        assert np.all(true[cp.air] == 0) and np.all(true[cp.contact] > 0)
        assert cp.air.sum() > 0.8 * 2 * 0.1 * meta["sampling"]["rate_Hz"]


def test_spikes_found_and_replaced():
    meta = synth_meta()
    rng = np.random.default_rng(3)
    n = len(synth_passes(meta, np.random.default_rng(0))[0][0].t_s)
    spikes = [(1, 40, 1, 60.0), (1, 900, 2, -45.0), (1, 1500, 3, 80.0), (2, 2000, 1, -35.0),
              (2, 200, 2, 50.0), (2, n - 30, 1, 40.0)]      # in air, at entry, in contact, ...
    passes, truth = synth_passes(meta, rng, noise=(2.0, 1.0), spikes=spikes)
    clean = chain.clean(synth_dataset(meta, passes))
    for ch, ratio, sd in (("fn", 1.0, 2.0), ("ft", 0.6, 1.0)):
        found = sorted((cp.index, s.t_s, s.samples, s.size_N) for cp in clean
                       for s in cp.channel(ch).spikes)
        want = sorted((k, t, w, size * ratio) for k, t, w, size in truth["spikes"])
        assert [(k, round(t, 6), w) for k, t, w, _ in found] == [(k, round(t, 6), w) for k, t, w, _ in want]
        for f, w in zip(found, want):
            assert f[3] == pytest.approx(w[3], abs=5 * sd)
    # replaced: at the spike samples the cleaned record is back within the noise
    for cp, p in zip(clean, passes):
        true = synth_clean_force(meta, p.y_mm)
        for k, i, w, _ in spikes:
            if k == cp.index:
                assert np.all(np.abs(cp.fn_N[i:i + w] - true[i:i + w]) < 5 * 2.0)


def test_no_spikes_flagged_on_clean_noise():
    rng = np.random.default_rng(8)
    t = np.arange(200_000) / 5000.0
    x = rng.normal(0, 3.0, len(t))
    out, spikes, mask = chain.despike(t, x)
    assert spikes == [] and not mask.any() and np.array_equal(out, x)
    # nor on a record with contact: a force ramp, a sinusoid and noise
    meta = synth_meta(n_passes=1)
    passes, _ = synth_passes(meta, rng)
    passes[0].fn_N += 8 * np.sin(2 * np.pi * 22 * passes[0].t_s)
    cp = chain.clean(synth_dataset(meta, passes))[0]
    assert cp.fn.spikes == [] and cp.ft.spikes == []


# ---- chain.record against the FIR's frequency response -----------------------------------------

@pytest.mark.parametrize("rate,taps,cut", [(5000.0, 41, 2500.0), (2500.0, 81, 1250.0),
                                           (2000.0, 101, 1000.0)])
def test_parse_anti_alias_of_the_shared_texts(rate, taps, cut):
    text = f"linear-phase FIR ({taps} taps, Hamming, cut-off {cut:g} Hz), zero delay"
    fir = chain.parse_anti_alias(text, 10000.0)
    assert (fir.taps, fir.window, fir.cutoff_hz) == (taps, "hamming", cut)
    assert chain.parse_anti_alias(fir.text(), 10000.0) == fir
    assert chain.parse_anti_alias("none", 10000.0) is None


@pytest.mark.parametrize("text,what", [
    ("Butterworth, 4th order, 2 kHz", "not a FIR"),
    ("linear-phase FIR (Hamming, cut-off 2500 Hz), zero delay", "number of taps"),
    ("linear-phase FIR (41 taps, Hamming), zero delay", "cut-off"),
    ("linear-phase FIR (41 taps, cut-off 2500 Hz), zero delay", "no window"),
    ("linear-phase FIR (41 taps, Hamming, cut-off 2500 Hz)", "zero"),
    ("linear-phase FIR (40 taps, Hamming, cut-off 2500 Hz), zero delay", "odd number"),
    ("linear-phase FIR (41 taps, Hamming, cut-off 6000 Hz), zero delay", "Nyquist"),
])
def test_parse_anti_alias_refuses_what_it_cannot_read(text, what):
    with pytest.raises(ValueError, match=what):
        chain.parse_anti_alias(text, 10000.0)


@pytest.mark.parametrize("rate", [5000.0, 2000.0])
@pytest.mark.parametrize("f_hz", [50.0, 700.0, 0.8, 0.96, 1.2, 1.6])
def test_record_of_a_sinusoid_is_the_fir_response(rate, f_hz):
    """A sinusoid of frequency f (given as a fraction of the record's Nyquist frequency
    when < 2) comes out of record() as A(f) times itself at the record's times, A the real
    amplitude response of firwin(taps, cut-off, hamming, fs = 10 kHz) (freqz with its
    delay M = (taps - 1)/2 removed: zero delay), whatever the aliasing after decimation."""
    meta = synth_meta(rate=rate)
    s = meta["sampling"]
    f = f_hz * rate / 2 if f_hz < 2 else f_hz
    taps = int(s["anti_alias"].split("(")[1].split()[0])
    h = signal.firwin(taps, rate / 2, window="hamming", fs=10000.0)
    _, H = signal.freqz(h, worN=[f], fs=10000.0)
    A = float(np.real(H[0] * np.exp(2j * np.pi * f * (taps - 1) / 2 / 10000.0)))
    t_sim = np.arange(0, 0.1, 1e-6)                   # a fine simulator step
    x = 10.0 * np.sin(2 * np.pi * f * t_sim + 0.3)
    t_out = 0.02 + np.arange(int(0.05 * rate)) / rate
    y = chain.record(t_sim, x, meta, t_out)
    want = A * 10.0 * np.sin(2 * np.pi * f * t_out + 0.3)
    # linear interpolation of a 1 us step: relative error below (pi f dt)^2 / 2
    assert np.max(np.abs(y - want)) < 10.0 * (1e-4 + (math.pi * f * 1e-6) ** 2)
    if f < 0.8 * rate / 2:
        assert abs(A - 1) < 0.01      # the passband passes


def test_record_two_channels_and_a_coarse_simulator_step():
    """A simulator step on the DAQ grid needs no interpolation: record() is exactly the
    centred FIR of the samples, on both channels at once."""
    meta = synth_meta(rate=2500.0)
    rng = np.random.default_rng(2)
    t_sim = np.arange(4000) / 10000.0
    x = rng.normal(0, 1, (4000, 2))
    t_out = t_sim[400:3600:4]
    y = chain.record(t_sim, x, meta["sampling"], t_out)
    h = signal.firwin(81, 1250.0, window="hamming", fs=10000.0)
    for c in range(2):
        full = np.convolve(x[:, c], h, mode="same")          # centred: zero delay
        assert np.allclose(y[:, c], full[400:3600:4], atol=1e-12)


# ---- chain.measure then chain.clean ----------------------------------------------------------

def test_measure_then_clean_recovers_noise_and_drift():
    meta = synth_meta(n_passes=3, rate=2500.0, air_s=0.25)
    rng = np.random.default_rng(21)
    spec = chain.MeasureSpec(rate_hz=2500.0, noise_sd_N=[3.0, 1.5],
                             drift_rate_N_per_s=[0.7, -0.5], offset_sd_N=1.0)
    assert spec.sampling_meta()["anti_alias"] == meta["sampling"]["anti_alias"]
    ref, _ = synth_passes(meta, rng, noise=(0, 0), offsets=[(0, 0)] * 3, rates=(0, 0))
    passes, truth_all = [], []
    for p in ref:
        t_sim = np.arange(p.t_s[0], p.t_s[-1], 4e-5)               # a 25 kHz simulator
        y_sim = np.interp(t_sim, p.t_s, p.y_mm)
        f_true = synth_clean_force(meta, y_sim)
        truth: dict = {}
        t, f = chain.measure(t_sim, np.column_stack([f_true, f_true / MU]), spec, rng, truth)
        assert np.allclose(np.diff(t), 1 / 2500.0) and t[0] == t_sim[0]
        passes.append(PassRecord(p.index, t, np.interp(t, t_sim, y_sim), f[:, 0], f[:, 1], p.z_mm))
        truth_all.append(truth)
    assert truth_all[0]["adc_noise_sd_N"][0] == pytest.approx(
        3.0 / math.sqrt(np.sum(signal.firwin(81, 1250.0, window="hamming", fs=10000.0) ** 2)))
    for cp, truth in zip(chain.clean(synth_dataset(meta, passes)), truth_all):
        for c, ch in enumerate(("fn", "ft")):
            r = cp.channel(ch)
            assert r.noise_sd_N == pytest.approx(spec.noise_sd_N[c], rel=0.12)   # 3.5 se
            assert abs(r.offset_N - truth["offset_N"][0][c]) < 4 * r.offset_se_N
            assert abs(r.rate_N_per_s - truth["rate_N_per_s"][c]) < 4 * r.rate_se_N_per_s
            assert r.spikes == []


def test_measure_adds_its_spikes_to_both_channels():
    rng = np.random.default_rng(4)
    spec = chain.MeasureSpec(rate_hz=5000.0, noise_sd_N=[2.0, 1.0], spikes=5)
    t_sim = np.arange(0, 2.0, 5e-5)
    truth: dict = {}
    t, f = chain.measure(t_sim, np.zeros((len(t_sim), 2)), spec, rng, truth)
    assert len(truth["spikes"]) == 5
    found = {round(s.t_s, 6) for s in chain.despike(t, f[:, 0])[1]}
    assert found == {round(s["t_s"], 6) for s in truth["spikes"]}
    for s in truth["spikes"]:
        assert s["size_N"][1] == pytest.approx(0.6 * s["size_N"][0])
        assert 12 * 2.0 <= abs(s["size_N"][0]) <= 40 * 2.0


# ---- make.py with a stand-in simulator -------------------------------------------------------

def stub_simulate(meta, effects, grit):
    """A stand-in for model.simulate: the eq. 13 force with a little white scatter (its
    "grit", a fifth of sigma), over the passes, on a 20 kHz step, the passes 0.7 s apart
    on its own clock."""
    op = meta["operating_point"]
    v = op["table_speed_m_per_min"] * 1000 / 60
    a, L = op["infeed_mm"], meta["workpiece"]["length_y_mm"]
    vs = math.pi * D_MM * op["wheel_rpm"] / 60
    F0 = 25.99e3 * B_MM * (v * a / vs) ** (1 - 0.11569)
    hc = math.sqrt(a * (D_MM - a))
    rng = np.random.default_rng(grit["seed"])
    out, t0 = [], 0.0
    for k in range(meta["passes"]["n_passes"]):
        y = np.arange(-hc - 0.2, L + hc + 0.2, v * 5e-5)
        t = t0 + (y - y[0]) / v
        fn = synth_clean_force(meta, y, F0) * (1 + 0.2 * grit["sigma"] * rng.standard_normal(len(y)))
        amp = effects.get("wobble", {}).get("amp_N", 0.0)
        fn += amp * np.sin(2 * np.pi * 25 * t) * (fn > 0)
        out.append({"t_s": t, "y_mm": y, "fn_N": fn, "ft_N": fn / MU})
        t0 = t[-1] + 0.7 + (meta["passes"]["return_stroke_s"] or 0)
    return out


@needs_shared
def test_make_writes_the_shared_format(tmp_path):
    out = tmp_path / "mk01"
    entry = make.make(out, "wobble", {"amp_N": 4.0}, infeed_mm=0.01, table_speed_m_per_min=10,
                      wheel_rpm=1322, passes=3, return_stroke_s=2.0, seed=9, spikes=3,
                      simulate=stub_simulate)
    shared = json.loads((SHARED / "ds03" / "meta.json").read_text())
    meta = json.loads((out / "meta.json").read_text())
    assert set(meta) == set(shared)
    for sec in shared:
        if isinstance(shared[sec], dict):
            assert set(meta[sec]) == set(shared[sec]), sec
    with (out / "measured.csv").open() as f, (SHARED / "ds03" / "measured.csv").open() as g:
        assert f.readline() == g.readline()
        row, srow = f.readline().strip().split(","), g.readline().strip().split(",")
        assert [len(x.partition(".")[2]) for x in row] == [len(x.partition(".")[2]) for x in srow]
    labels = json.loads((out / "labels.json").read_text())
    assert labels["datasets"]["mk01"] == entry
    assert entry["effect"] == "wobble" and entry["params"] == {"amp_N": 4.0}
    # it reads back, on the shared clock, and clean finds what make put in
    ds = dataset.read(out)
    assert ds.passes[0].t_s[0] == 0.0
    for a, b in zip(ds.passes[:-1], ds.passes[1:]):
        assert b.t_s[0] - a.t_s[-1] - 1 / ds.rate_hz == pytest.approx(2.0, abs=1e-5)
    art = entry["artefacts"]
    found = []
    for cp in chain.clean(ds):
        for ch in ("fn", "ft"):
            r = cp.channel(ch)
            assert abs(r.offset_N - art["drift"][ch]["offset_N"][cp.index - 1]) < 4 * r.offset_se_N + 1e-3
            assert abs(r.rate_N_per_s - art["drift"][ch]["rate_N_per_s"]) < 4 * r.rate_se_N_per_s
            assert r.noise_sd_N == pytest.approx(art["noise_sd_N"][ch], rel=0.12)
        found += [round(s.t_s, 4) for s in cp.fn.spikes]
    assert sorted(found) == sorted(round(s["t_s"], 4) for s in art["spikes"])


def test_make_is_reproducible_and_merges_labels(tmp_path):
    lab = tmp_path / "labels.json"
    kw = dict(infeed_mm=0.005, table_speed_m_per_min=15, wheel_rpm=1490, passes=1, seed=4,
              labels=lab, simulate=stub_simulate)
    e1 = make.make(tmp_path / "a", "none", {}, **kw)
    e2 = make.make(tmp_path / "b", "none", {}, **kw)
    assert (tmp_path / "a" / "measured.csv").read_bytes() == (tmp_path / "b" / "measured.csv").read_bytes()
    assert set(json.loads(lab.read_text())["datasets"]) == {"a", "b"}
    assert e1["artefacts"] == e2["artefacts"] and e1["return_stroke_s"] is None
    assert json.loads((tmp_path / "a" / "meta.json").read_text())["passes"]["return_stroke_s"] is None


def test_gap_make_command_line(tmp_path, monkeypatch, capsys):
    from grindtools import cli
    monkeypatch.setattr(make, "default_simulate", lambda: stub_simulate)
    rc = cli.main(["gap-make", "--effect", "wobble", "--param", "amp_N=3", "--infeed-mm", "0.01",
                   "--table-speed-m-per-min", "10", "--wheel-rpm", "1322", "--passes", "2",
                   "--return-stroke-s", "1.5", "--seed", "2", "--rate-hz", "2500",
                   "--out", str(tmp_path / "d"), "--quiet"])
    assert rc == 0
    ds = dataset.read(tmp_path / "d")
    assert ds.rate_hz == 2500.0 and len(ds.passes) == 2
    e = json.loads((tmp_path / "d" / "labels.json").read_text())["datasets"]["d"]
    assert e["params"] == {"amp_N": 3.0} and e["return_stroke_s"] == 1.5
    rc = cli.main(["gap-make", "--effect", "wobble", "--param", "amp_N", "--infeed-mm", "0.01",
                   "--table-speed-m-per-min", "10", "--wheel-rpm", "1322",
                   "--out", str(tmp_path / "e")])
    assert rc == 2 and "KEY=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


# ---- bad input: a DatasetError naming the file, the pass and the problem ------------------------

@pytest.fixture
def good(tmp_path):
    meta = synth_meta(n_passes=3)
    passes, _ = synth_passes(meta, np.random.default_rng(1))
    folder = write_folder(tmp_path / "ds", meta, passes)
    dataset.read(folder)             # the unspoilt folder is valid
    return folder


def _lines(folder: Path) -> list[str]:
    return (folder / "measured.csv").read_text().splitlines()


def _put_lines(folder: Path, lines: list[str]) -> None:
    (folder / "measured.csv").write_text("\n".join(lines) + "\n")


def _edit_meta(folder: Path, fn) -> None:
    m = json.loads((folder / "meta.json").read_text())
    fn(m)
    (folder / "meta.json").write_text(json.dumps(m))


def _first_line_of_pass(folder: Path, k: int) -> int:
    for i, ln in enumerate(_lines(folder)[1:], start=2):
        if ln.endswith(f",{k}"):
            return i
    raise AssertionError(k)


def _expect(folder: Path, file: str, *parts: str) -> DatasetError:
    with pytest.raises(DatasetError) as ei:
        dataset.read(folder)
    msg = str(ei.value)
    assert str(folder / file) in msg, msg
    for p in parts:
        assert p in msg, (p, msg)
    return ei.value


def test_bad_missing_column(good):
    _put_lines(good, [ln.rpartition(",")[0] if i else "t_s,y_mm,fn_N,ft_N" for i, ln in
                      enumerate(_lines(good))])
    _expect(good, "measured.csv", "line 1", "missing column 'pass'")


@pytest.mark.parametrize("col,kind", [("fn_kN", "units not the format's 'kN'"),
                                      ("fn_lbs", "unknown units 'lbs'")])
def test_bad_column_units(good, col, kind):
    L = _lines(good)
    L[0] = L[0].replace("fn_N", col)
    _put_lines(good, L)
    _expect(good, "measured.csv", f"column '{col}'", kind, "'fn_N', in N")


@pytest.mark.parametrize("pass_, offset, col, value, what", [
    (2, 10, 2, "12.5.3", "fn_N = '12.5.3' is not a number"),
    (2, 10, 3, "abc", "ft_N = 'abc' is not a number"),
    (3, 5, 2, "nan", "fn_N is NaN"),
], ids=["non_numeric", "text", "nan"])
def test_bad_value(good, pass_, offset, col, value, what):
    L = _lines(good)
    i = _first_line_of_pass(good, pass_) + offset
    f = L[i - 1].split(",")
    f[col] = value
    L[i - 1] = ",".join(f)
    _put_lines(good, L)
    _expect(good, "measured.csv", f"line {i} (pass {pass_})", what)


def test_bad_time_not_increasing(good):
    L = _lines(good)
    i = _first_line_of_pass(good, 2) + 100
    L[i - 1], L[i] = L[i], L[i - 1]
    _put_lines(good, L)
    _expect(good, "measured.csv", f"line {i + 1} (pass 2)", "time must increase within a pass")


def test_bad_passes_out_of_order(good):
    L = _lines(good)
    a, b = _first_line_of_pass(good, 2), _first_line_of_pass(good, 3)
    _put_lines(good, L[:a - 1] + L[b - 1:] + L[a - 1:b - 1])     # passes 1, 3, 2
    _expect(good, "measured.csv", f"line {a} (pass 3)", "pass 3 after pass 1",
            "passes out of order")
    _put_lines(good, L + L[1:a - 1])                             # passes 1, 2, 3, 1
    _expect(good, "measured.csv", f"line {len(L) + 1} (pass 1)", "pass 1 after pass 3",
            "passes out of order")


def test_bad_pass_missing(good):
    L = _lines(good)
    a, b = _first_line_of_pass(good, 2), _first_line_of_pass(good, 3)
    _put_lines(good, L[:a - 1] + L[b - 1:])                      # passes 1, 3
    _expect(good, "measured.csv", f"line {a} (pass 3)", "pass 2 is missing")


def test_bad_passes_not_from_one(good):
    L = [ln if i == 0 else ln.rpartition(",")[0] + "," + str(int(ln.rpartition(",")[2]) + 1)
         for i, ln in enumerate(_lines(good))]
    _put_lines(good, L)
    _expect(good, "measured.csv", "line 2 (pass 2)", "passes must be numbered 1, 2, ..., N")


def test_bad_n_passes_contradicts_the_data(good):
    _edit_meta(good, lambda m: m["passes"].update(n_passes=4))
    _expect(good, "measured.csv", "passes.n_passes = 4", "the data have 3 passes")


def test_bad_rate_contradicts_the_time_step(good):
    def f(m):
        m["sampling"].update(rate_Hz=2500.0, decimation=4,
                             anti_alias="linear-phase FIR (81 taps, Hamming, cut-off 1250 Hz), zero delay")
    _edit_meta(good, f)
    e = _expect(good, "measured.csv", "(pass 1)", "time step 0.0002 s", "sampling.rate_Hz = 2500")
    assert e.pass_index == 1


def test_bad_rate_times_decimation(good):
    _edit_meta(good, lambda m: m["sampling"].update(decimation=3))
    _expect(good, "meta.json", "sampling.rate_Hz = 5000 x sampling.decimation = 3")


def test_bad_y_range_contradicts_the_length(good):
    _edit_meta(good, lambda m: m["workpiece"].update(length_y_mm=80.0))
    _expect(good, "meta.json", "y_range_mm = [0, 60] spans 60 mm", "length_y_mm = 80")


def test_bad_workpiece_longer_than_the_record(good):
    _edit_meta(good, lambda m: m["workpiece"].update(length_y_mm=200.0, y_range_mm=[0, 200.0]))
    _expect(good, "measured.csv", "pass 1", "does not cross the workpiece")


def test_bad_table_speed_contradicts_dy_dt(good):
    _edit_meta(good, lambda m: m["operating_point"].update(table_speed_m_per_min=12.0))
    _expect(good, "measured.csv", "pass 1", "dy/dt = 166.667 mm/s",
            "table_speed_m_per_min = 12", "200 mm/s")


def test_bad_return_stroke_contradicts_the_gaps(good):
    _edit_meta(good, lambda m: m["passes"].update(return_stroke_s=2.0))
    _expect(good, "measured.csv", "pass 2", "s after pass 1 ends", "return_stroke_s = 2")


def test_bad_pass_without_contact(good):
    """Pass 2's normal force is noise and offset only (the wheel never touched); a small
    force well above the noise is contact all the same."""
    L = _lines(good)
    rng = np.random.default_rng(0)
    rows = range(_first_line_of_pass(good, 2) - 1, _first_line_of_pass(good, 3) - 1)
    small = list(L)
    for i in rows:
        f = L[i].split(",")
        y = float(f[1])
        true = synth_clean_force(synth_meta(), np.array([y]))[0]
        f[2] = f"{0.7 + rng.normal(0, 2.0):.3f}"
        L[i] = ",".join(f)
        f[2] = f"{0.7 + 0.05 * true + rng.normal(0, 2.0):.3f}"      # 7.5 N under the wheel
        small[i] = ",".join(f)
    _put_lines(good, small)
    dataset.read(good)
    _put_lines(good, L)
    _expect(good, "measured.csv", "pass 2", "no contact", "not above the noise")


@pytest.mark.parametrize("side", ["before", "after"])
def test_bad_pass_without_air(good, side):
    _edit_meta(good, lambda m: m["passes"].update(return_stroke_s=None))  # the gap changes
    L = _lines(good)
    a, b = _first_line_of_pass(good, 2), _first_line_of_pass(good, 3)
    body = L[a - 1:b - 1]
    keep = [ln for ln in body if (float(ln.split(",")[1]) > -3.0 if side == "before"
                                  else float(ln.split(",")[1]) < 63.0)]
    _put_lines(good, L[:a - 1] + keep + L[b - 1:])
    _expect(good, "measured.csv", "pass 2", f"no air segment {side} the contact",
            "amplifier offset")


@pytest.mark.parametrize("edit,parts", [
    (lambda m: m["operating_point"].update(infeed_um=m["operating_point"].pop("infeed_mm")),
     ["operating_point.infeed_um: unknown units 'um'", "operating_point.infeed_mm"]),
    (lambda m: m["sampling"].update(rate_kHz=m["sampling"].pop("rate_Hz") / 1000),
     ["sampling.rate_kHz: unknown units 'kHz'"]),
    (lambda m: m["columns"].update(fn_N="normal force on the workpiece, kN (> 0 down)"),
     ["columns.fn_N", "units not the format's 'kN'", "in N"]),
    (lambda m: m.pop("sampling"), ["section 'sampling' missing"]),
    (lambda m: m["wheel"].pop("diameter_mm"), ["missing key wheel.diameter_mm"]),
    (lambda m: m["wheel"].update(diameter_mm="400"), ["wheel.diameter_mm = \"400\": expected a number > 0"]),
    (lambda m: m["sampling"].update(anti_alias="Bessel, 2 kHz"), ["sampling.anti_alias", "not a FIR"]),
])
def test_bad_meta(good, edit, parts):
    _edit_meta(good, edit)
    _expect(good, "meta.json", *parts)


def test_bad_malformed_json(good):
    (good / "meta.json").write_text('{\n "dataset": "x",\n "passes": {"n_passes": 3,}\n}')
    _expect(good, "meta.json", "line 3", "malformed JSON")
    (good / "meta.json").write_text('{"dataset": NaN}')
    _expect(good, "meta.json", "malformed JSON", "NaN is not JSON")


def test_bad_non_utf8(good):
    raw = (good / "measured.csv").read_bytes()
    i = raw.index(b"\n", 500)
    (good / "measured.csv").write_bytes(raw[:i] + b"\xff\xfe" + raw[i:])
    _expect(good, "measured.csv", "not UTF-8", "byte 0xff")
    (good / "meta.json").write_bytes(b'{"dataset": "caf\xe9"}')
    _expect(good, "meta.json", "not UTF-8")


def test_bad_wrong_field_count(good):
    L = _lines(good)
    i = _first_line_of_pass(good, 3) + 3
    L[i - 1] += ",7"
    _put_lines(good, L)
    _expect(good, "measured.csv", f"line {i} (pass 3)", "6 fields, the header has 5")


def test_bad_not_a_dataset(tmp_path):
    (tmp_path / "x").mkdir()
    with pytest.raises(DatasetError, match="not a dataset"):
        dataset.read(tmp_path / "x")
    with pytest.raises(DatasetError, match="no such file or folder"):
        dataset.read(tmp_path / "nothing")


# ---- sim run folders and LCM logs ---------------------------------------------------------------

SIM_ARGS = ["--workpiece-length-mm", "40", "--passes", "2", "--table-speed-m-per-min", "10",
            "--machine", str(ROOT / "examples" / "machine_paper.toml"), "--quiet"]


def _forces(folder: Path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(folder / "forces.csv", delimiter=",", names=True)
    return {n: a[n] for n in a.dtype.names}


@needs_lib
@pytest.mark.parametrize("spin", [1, -1])
def test_simrun_in_the_dataset_frame(tmp_path, spin):
    """fn_N is the library's fz_N (> 0: the wheel presses the workpiece down); ft_N is
    -spin fy_N, > 0 along the cutting velocity on +Y and -Y strokes, and close to the
    process-frame ft (the contact angle's projection is a few per cent); y rises from the
    entry edge in both strokes."""
    out = tmp_path / f"run{spin}"
    r = grind_cli("sim", "--out", str(out), *SIM_ARGS, "--set", f"wheel.spin={spin}")
    assert r.returncode == 0, r.stderr
    ds = dataset.read(out)
    assert ds.kind == "simrun" and len(ds.passes) == 2
    lib = _forces(out)
    summ = json.loads((out / "summary.json").read_text())
    assert ds.rate_hz == pytest.approx(1 / summ["dt_s"])
    assert ds.meta["sampling"]["anti_alias"] == "none"
    assert [s["direction"] for s in ds.meta["passes"]["strokes"]] == [1, -1]
    for p in ds.passes:
        sel = lib["pass"] == p.index - 1
        assert np.array_equal(p.fn_N, lib["fz_N"][sel])
        assert np.array_equal(p.ft_N, -spin * lib["fy_N"][sel])
        assert np.all(np.diff(p.y_mm) > 0) and p.y_mm[0] < 0 < 40 < p.y_mm[-1]
        assert p.z_mm == pytest.approx(-0.01 * p.index)
        on = lib["fn_N"][sel] > 0.5 * lib["fn_N"][sel].max()
        assert np.all(p.fn_N[on] > 0) and np.all(p.ft_N[on] > 0)
        assert np.median(p.ft_N[on]) == pytest.approx(np.median(lib["ft_N"][sel][on]), rel=0.05)
        assert np.median(p.fn_N[on]) == pytest.approx(np.median(lib["fn_N"][sel][on]), rel=0.05)
    cps = chain.clean(ds)
    assert all(cp.fn.offset_N == 0 and cp.fn.spikes == [] for cp in cps)
    assert np.array_equal(cps[0].fn_N, ds.passes[0].fn_N)


@needs_lib
def test_simrun_record_every(tmp_path):
    out = tmp_path / "run"
    r = grind_cli("sim", "--out", str(out), *SIM_ARGS, "--record-every", "3")
    assert r.returncode == 0, r.stderr
    ds = dataset.read(out / "forces.csv")
    summ = json.loads((out / "summary.json").read_text())
    assert ds.rate_hz == pytest.approx(1 / (3 * summ["dt_s"]))


@needs_lib
def test_simrun_bad_summary(tmp_path):
    out = tmp_path / "run"
    assert grind_cli("sim", "--out", str(out), *SIM_ARGS).returncode == 0
    s = json.loads((out / "summary.json").read_text())
    del s["config"]
    (out / "summary.json").write_text(json.dumps(s))
    with pytest.raises(DatasetError, match=r"summary\.json: no resolved configuration"):
        dataset.read(out)


def test_lcmlog_equals_its_forces_csv(tmp_path):
    """A ./grind cosim folder read as its LCM log and as its forces.csv: the same passes,
    forces and meta (but the sensor text) at every step (the daemons' own logs hold every
    one); steps missing from a log (one edited here) are filled in by interpolation when
    few, refused when a long run is gone or the log is cut short, naming the pass."""
    import re
    import subprocess
    import sys
    from grindtools import lcmlog
    out = tmp_path / "co"
    r = subprocess.run([sys.executable, "-m", "grindtools", "cosim", "--out", str(out), *SIM_ARGS,
                        "--no-pictures"], capture_output=True, text=True, env=cosim_env(),
                       timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    axis_t, force_t = lcmlog._grindmsg()
    ev = lcmlog.read_events(out / "cosim.lcmlog")
    steps = {lcmlog.AXIS: set(), lcmlog.FORCE: set()}
    for _, ch, data, _ in ev.events:
        if ch in steps:
            steps[ch].add((axis_t if ch == lcmlog.AXIS else force_t).decode(data).step)
    logged = steps[lcmlog.AXIS] & steps[lcmlog.FORCE]
    summ = json.loads((out / "summary.json").read_text())
    first = np.cumsum([0] + [p["steps"] for p in summ["passes"]])

    def compare(ds: Dataset, ref: Dataset, drop: set[int] = frozenset()) -> None:
        assert len(ds.passes) == len(ref.passes) == 2
        for k, (a, b) in enumerate(zip(ds.passes, ref.passes)):
            assert len(a.t_s) == len(b.t_s)
            g = first[k] + np.arange(len(a.t_s))
            ok = np.array([s in logged and s not in drop for s in g])
            assert np.allclose(a.t_s, b.t_s, rtol=1e-8, atol=1e-9)
            for x, y in ((a.y_mm, b.y_mm), (a.fn_N, b.fn_N), (a.ft_N, b.ft_N)):
                assert np.allclose(x[ok], y[ok], rtol=1e-8, atol=1e-6)   # %.9g in forces.csv
                # filled in: between the neighbours' values
                for i in np.flatnonzero(~ok):
                    lo, hi = i - 1, i + 1
                    while lo > 0 and not ok[lo]:
                        lo -= 1
                    while hi < len(ok) - 1 and not ok[hi]:
                        hi += 1
                    assert min(x[lo], x[hi]) - 1e-6 <= x[i] <= max(x[lo], x[hi]) + 1e-6

    # the daemons log every step themselves (docs/cosim.md, "The log"): the log holds all
    # of forces.csv's steps (its row count, the dynamics daemon's records), none filled in
    summ_steps = int(summ["steps"])
    assert logged == set(range(summ_steps)), (summ_steps, summ_steps - len(logged))
    log = dataset.read(out)                      # the folder: its log is read
    assert "filled in" not in log.meta["sampling"]["sensor"]
    csv = dataset.read(out / "forces.csv")
    assert log.kind == "lcmlog" and csv.kind == "simrun" and log.rate_hz == csv.rate_hz
    compare(log, csv)
    assert {k: v for k, v in log.meta.items() if k not in ("source", "sampling")} == \
           {k: v for k, v in csv.meta.items() if k not in ("source", "sampling")}

    def without(lo: int, hi: int, name: str) -> Path:
        d = tmp_path / name
        d.mkdir()
        shutil.copy(out / "summary.json", d / "summary.json")
        with (d / "cosim.lcmlog").open("wb") as f:
            for num, ch, data, _ in ev.events:
                if ch == lcmlog.FORCE and lo <= force_t.decode(data).step < hi:
                    continue
                f.write(lcmlog.HEADER.pack(lcmlog.SYNC, num, 0, len(ch), len(data))
                        + ch.encode() + data)
        return d

    s0 = int(first[0] + summ["passes"][0]["steps"] // 2)
    few = dataset.read(without(s0, s0 + 5, "few"))
    compare(few, csv, set(range(s0, s0 + 5)))
    assert "filled in by linear interpolation" in few.meta["sampling"]["sensor"]
    with pytest.raises(DatasetError) as ei:
        dataset.read(without(s0, s0 + 150, "many"))
    m = re.search(r"cosim\.lcmlog: pass 1: (\d+) of its \d+ steps are missing .*the longest gap "
                  r"(\d+) steps", str(ei.value))
    assert m and int(m.group(1)) >= 150 and int(m.group(2)) >= 150, str(ei.value)
    # a log cut short: the last pass has steps missing
    raw = (out / "cosim.lcmlog").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    shutil.copy(out / "summary.json", cut / "summary.json")
    (cut / "cosim.lcmlog").write_bytes(raw[:int(len(raw) * 0.8)])
    with pytest.raises(DatasetError, match=r"cosim\.lcmlog: pass 2: .* steps are missing"):
        dataset.read(cut)


for _m in cosim_marks(300):
    test_lcmlog_equals_its_forces_csv = _m(test_lcmlog_equals_its_forces_csv)


def test_make_hands_grit_and_the_return_stroke_to_the_simulator(tmp_path):
    """simulate gets grit and return_stroke_s = R + 2 x 0.25 s when its signature takes
    them; a simulator that spaces its passes so gives records with no clock warning, one
    that takes no grit is refused unless --grit-sigma 0."""
    seen = {}

    def spaced(meta, effects=None, *, grit=None, return_stroke_s=None):
        seen.update(grit=grit, return_stroke_s=return_stroke_s)
        recs = stub_simulate(meta, effects or {}, grit)
        t_end = recs[0]["t_s"][-1]
        for r in recs[1:]:                       # stroke end to next stroke start: the value
            r["t_s"] = r["t_s"] - r["t_s"][0] + t_end + (r["t_s"][1] - r["t_s"][0]) + return_stroke_s
            t_end = r["t_s"][-1]
        return recs

    e = make.make(tmp_path / "a", "none", {}, infeed_mm=0.01, table_speed_m_per_min=10,
                  wheel_rpm=1322, passes=3, return_stroke_s=1.5, seed=1, grit_sigma=0.08,
                  simulate=spaced)
    assert seen["return_stroke_s"] == pytest.approx(2.0)
    assert seen["grit"]["sigma"] == 0.08 and seen["grit"]["tau_s"] == 2e-4
    assert e["warnings"] == [] and e["reality"]["grit_sigma"] == 0.08
    assert max(e["clock_shift_s"]) - min(e["clock_shift_s"]) < 0.05

    def no_grit(meta, effects=None):
        return stub_simulate(meta, effects or {}, {"sigma": 0.0, "seed": 1})

    with pytest.raises(make.MakeError, match="takes no grit.*--grit-sigma 0"):
        make.make(tmp_path / "b", "none", {}, infeed_mm=0.01, table_speed_m_per_min=10,
                  wheel_rpm=1322, passes=2, seed=1, grit_sigma=0.08, simulate=no_grit)
    assert not (tmp_path / "b").exists()
    e = make.make(tmp_path / "b", "none", {}, infeed_mm=0.01, table_speed_m_per_min=10,
                  wheel_rpm=1322, passes=2, seed=1, grit_sigma=0.0, simulate=no_grit)
    assert e["warnings"] and "not spaced as the dataset's clock" in e["warnings"][0]


@needs_lib
def test_gap_make_with_the_library(tmp_path):
    """./grind gap-make end to end with model.simulate (the library; grit off until it
    lands there): the dataset reads back and clean recovers what was drawn."""
    out = tmp_path / "real"
    r = grind_cli("gap-make", "--effect", "none", "--infeed-mm", "0.01",
                  "--table-speed-m-per-min", "10", "--wheel-rpm", "1322", "--passes", "2",
                  "--seed", "3", "--grit-sigma", "0", "--spikes", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    ds = dataset.read(out)
    lab = json.loads((out / "labels.json").read_text())["datasets"]["real"]
    art = lab["artefacts"]
    found = []
    for cp in chain.clean(ds):
        for ch in ("fn", "ft"):
            rep = cp.channel(ch)
            assert abs(rep.offset_N - art["drift"][ch]["offset_N"][cp.index - 1]) < 4 * rep.offset_se_N + 1e-3
            assert abs(rep.rate_N_per_s - art["drift"][ch]["rate_N_per_s"]) < 4 * rep.rate_se_N_per_s
            assert rep.noise_sd_N == pytest.approx(art["noise_sd_N"][ch], rel=0.12)
        found += [round(s.t_s, 4) for s in cp.fn.spikes]
        # the force under the wheel is the simulation's: near eq. 13 less the machine's give
        assert 0.5 * lab["mean_fn_N"] < np.median(cp.fn_N[cp.contact]) < 1.5 * lab["mean_fn_N"]
    assert sorted(found) == sorted(round(s["t_s"], 4) for s in art["spikes"])
