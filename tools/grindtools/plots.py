"""Pictures of a run: the ground surface and the force time series (matplotlib, Agg).

Each picture is made in two parts: prepare_* reduces the run's data (numpy, in the caller's
process) to what the picture can show -- the surface to at most PICTURE_COLS columns, the
force series to a min/max envelope per pixel column -- and draw_* draws that with
matplotlib.  The files (surface.gsf, surface.x3p, forces.csv) keep the full resolution.
Painter draws in forked processes (two where there are two CPUs) that import matplotlib
while the simulation runs, so that a ./grind sim pays the import beside its own work and
draws its pictures side by side; the *_png functions draw in the caller's process, for
everyone else.

matplotlib is used through its object API (Figure, FigureCanvasAgg) without pyplot, and
the layout is fixed (no tight_layout, which draws every figure twice to measure it).
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import sys
from pathlib import Path

import numpy as np

PICTURE_COLS = 1600   # Y samples a surface picture keeps: more than the axes' pixels
ENVELOPE_COLS = 2000  # time bins of the force picture (min and max each): ~2 per pixel
DPI = 110


def reduced(a: np.ndarray, cols: int = PICTURE_COLS) -> np.ndarray:
    """a (X by Y) with Y reduced to at most cols columns by means of k consecutive ones
    (the picture is about 1,100 pixels wide; the files keep the full resolution); the
    last ny mod k columns (under k dy) are left out of the picture."""
    ny = a.shape[1]
    k = -(-ny // cols)
    if k <= 1:
        return a
    n = ny // k
    return a[:, :n * k].reshape(a.shape[0], n, k).mean(axis=2)


def _shown_ny(ny: int, cols: int = PICTURE_COLS) -> int:
    """How many of ny columns reduced() keeps."""
    k = -(-ny // cols)
    return ny if k <= 1 else (ny // k) * k


def envelope(t: np.ndarray, v: np.ndarray, bins: int = ENVELOPE_COLS) -> tuple[np.ndarray, np.ndarray]:
    """The series (t, v) as a line through each bin's minimum and maximum, in time order
    within the bin: drawn as a line it covers the pixels the full series would (a bin is
    at most half a pixel wide), with 2 points a bin instead of all of them."""
    n = len(v)
    if n <= 2 * bins:
        return t, v
    k = -(-n // bins)
    m = n // k
    vv, tt = v[:m * k].reshape(m, k), t[:m * k].reshape(m, k)
    lo, hi = vv.argmin(axis=1), vv.argmax(axis=1)
    first, last = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(m)
    idx = np.stack([first, last], axis=1)
    tt2 = tt[rows[:, None], idx].ravel()
    vv2 = vv[rows[:, None], idx].ravel()
    if m * k < n:  # the tail, as it is
        tt2, vv2 = np.concatenate([tt2, t[m * k:]]), np.concatenate([vv2, v[m * k:]])
    return tt2, vv2


# ---- prepare: numpy, small results ------------------------------------------------------

def prepare_surface(heights_m: np.ndarray, dx_m: float, dy_m: float, title: str,
                    zr_m: np.ndarray | None = None) -> dict:
    """Height map in um relative to the original top face: Y (feed) across, X (traverse) up.
    zr_m: reduced(heights_m), when the caller has it (prepare_render uses it too)."""
    nx, ny = heights_m.shape
    zr_m = reduced(heights_m) if zr_m is None else zr_m
    return {"kind": "surface", "z_um": zr_m * 1e6,
            "lo": float(heights_m.min() * 1e6), "hi": float(heights_m.max() * 1e6),
            "extent": (0, _shown_ny(ny) * dy_m * 1e3, 0, nx * dx_m * 1e3), "title": title}


def prepare_render(heights_m: np.ndarray, dx_m: float, dy_m: float, title: str,
                   zr_m: np.ndarray | None = None) -> dict:
    """A shaded relief of the surface's deviation from its mean plane, as the eye sees
    waviness under raking light on the real part (the paper's Fig. 6).  zr_m:
    reduced(heights_m), when the caller has it."""
    nx, ny = heights_m.shape
    width_m = nx * dx_m
    if nx < 2:   # a strip one column wide (./grind gap's): shade it as two equal columns
        heights_m = np.repeat(heights_m, 2, axis=0)
        dx_m = width_m / 2
        nx = 2
        zr_m = None
    # remove the best plane so that the relief shows waviness, not the infeed: the least
    # squares plane over the full regular grid in closed form (x and y are uncorrelated
    # there, so each slope is its own covariance ratio), then the picture's reduced grid;
    # in metres over the full grid (one pass each), um from there
    x = (np.arange(nx) - (nx - 1) / 2) * dx_m
    y = (np.arange(ny) - (ny - 1) / 2) * dy_m
    zm = float(heights_m.mean()) * 1e6
    bx = float(heights_m.mean(axis=1) @ x) * 1e6 / (x @ x) if nx > 1 else 0.0
    by = float(heights_m.mean(axis=0) @ y) * 1e6 / (y @ y) if ny > 1 else 0.0
    # the full grid's extremes of the deviation, one row of the plane at a time (in
    # metres: small temporaries that stay in the cache)
    plane_x = (zm + bx * x) * 1e-6
    by_y = by * 1e-6 * y
    dmin, dmax = np.inf, -np.inf
    for i in range(nx):
        r = heights_m[i] - by_y
        dmin, dmax = min(dmin, float(r.min()) - plane_x[i]), max(dmax, float(r.max()) - plane_x[i])
    dmin, dmax = dmin * 1e6, dmax * 1e6
    zr = (reduced(heights_m) if zr_m is None else zr_m) * 1e6
    yr = reduced(y[None, :])[0]
    dev = zr - (zm + bx * x[:, None] + by * yr[None, :])
    dyr = dy_m * _shown_ny(ny) / zr.shape[1]
    lo, hi = np.percentile(dev, [2, 98])  # edges (entry, exit dig-in) must not set the scale
    return {"kind": "render", "dev": dev, "lo": float(lo), "hi": float(hi),
            "vert_exag": 2e3 * dyr / 1e-5, "dxp": dyr * 1e6, "dyp": dx_m * 1e6,
            "extent": (0, _shown_ny(ny) * dy_m * 1e3, 0, width_m * 1e3),
            "title": title + f"  (deviation from plane: {dmin:.2f} .. {dmax:.2f} um)"}


def prepare_forces(records: np.ndarray, title: str, lowpass_hz: float) -> dict:
    """Normal and tangential force (process frame): raw and the paper's low-pass view
    (§4.2); the MRR below.  Each series as its envelope (envelope())."""
    from .sim import COLUMNS
    col = COLUMNS.index
    t = records[:, col("t_s")]
    lines = {}
    for name in ("fn_raw_N", "ft_raw_N", "fn_lowpass_N", "ft_lowpass_N"):
        lines[name] = envelope(t, records[:, col(name)])
    lines["mrr"] = envelope(t, records[:, col("mrr_m3_per_s")] * 1e9)
    return {"kind": "forces", "lines": lines, "title": title, "lowpass_hz": lowpass_hz}


def prepare_waviness(w, x_mm: float, title: str) -> dict:
    return {"kind": "waviness", "position": w.position, "profile": w.profile,
            "title": f"{title} at X = {x_mm:.1f} mm: Wt = {w.wt:.3f} um, Wa = {w.wa:.3f} um"}


# ---- draw: matplotlib ---------------------------------------------------------------------

def _figure(size):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _title(ax, text: str) -> None:
    """The axes' title where matplotlib would put it over axes with nothing above them
    (y = 1, the default pad), given: left to itself it measures every tick label's box to
    find that place, at each draw (a third of a picture's time)."""
    ax.set_title(text, y=1.0)


def draw(path: Path, p: dict) -> None:
    """Draws a prepared picture p into path (PNG)."""
    kind = p["kind"]
    if kind == "surface":
        fig = _figure((10, 4.2))
        ax = fig.add_axes((0.075, 0.12, 0.80, 0.80))
        cax = fig.add_axes((0.89, 0.12, 0.02, 0.80))
        im = ax.imshow(p["z_um"], origin="lower", aspect="auto", cmap="viridis",
                       interpolation="antialiased", extent=p["extent"], vmin=p["lo"],
                       vmax=p["hi"])
        ax.set_xlabel("Y, table feed (mm)")
        ax.set_ylabel("X, traverse (mm)")
        _title(ax, p["title"])
        fig.colorbar(im, cax=cax, label="height (um)")
    elif kind == "render":
        from matplotlib import colormaps
        from matplotlib.colors import LightSource
        ls = LightSource(azdeg=315, altdeg=35)
        shaded = ls.shade(np.clip(p["dev"], p["lo"], p["hi"]).T, cmap=colormaps["copper"],
                          vmin=p["lo"], vmax=p["hi"], vert_exag=p["vert_exag"],
                          blend_mode="soft", dx=p["dxp"], dy=p["dyp"])
        fig = _figure((10, 4.2))
        ax = fig.add_axes((0.075, 0.12, 0.905, 0.80))
        ax.imshow(np.transpose(shaded, (1, 0, 2)), origin="lower", aspect="auto",
                  extent=p["extent"])
        ax.set_xlabel("Y, table feed (mm)")
        ax.set_ylabel("X, traverse (mm)")
        _title(ax, p["title"])
    elif kind == "forces":
        fig = _figure((10, 6))
        a1 = fig.add_axes((0.075, 0.52, 0.905, 0.42))
        a2 = fig.add_axes((0.075, 0.08, 0.905, 0.38), sharex=a1)
        L, hz = p["lines"], p["lowpass_hz"]
        a1.plot(*L["fn_raw_N"], color="0.7", lw=0.5, label="Fn raw")
        a1.plot(*L["ft_raw_N"], color="0.82", lw=0.5, label="Ft raw")
        a1.plot(*L["fn_lowpass_N"], color="C0", lw=1.1, label=f"Fn {hz:g} Hz low-pass")
        a1.plot(*L["ft_lowpass_N"], color="C1", lw=1.1, label=f"Ft {hz:g} Hz low-pass")
        a1.set_ylabel("force (N)")
        a1.legend(loc="upper right", fontsize=8, ncol=2)
        _title(a1, p["title"])
        a1.tick_params(labelbottom=False)
        a2.plot(*L["mrr"], color="C2", lw=1.0)
        a2.set_ylabel("MRR (mm^3/s)")
        a2.set_xlabel("time (s)")
    elif kind == "waviness":
        fig = _figure((10, 3.2))
        ax = fig.add_axes((0.075, 0.16, 0.905, 0.74))
        ax.plot(p["position"], p["profile"], color="C3", lw=0.9)
        ax.set_xlabel("Y, table feed (mm)")
        ax.set_ylabel("waviness (um)")
        _title(ax, p["title"])
        ax.grid(alpha=0.3)
    else:
        raise ValueError(f"unknown picture {kind!r}")
    fig.savefig(path, pil_kwargs={"compress_level": 1})   # zlib level 1: a third of level 6's time


# ---- in the caller's process ------------------------------------------------------------

def surface_png(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float, title: str) -> None:
    draw(path, prepare_surface(heights_m, dx_m, dy_m, title))


def surface_render_png(path: Path, heights_m: np.ndarray, dx_m: float, dy_m: float,
                       title: str) -> None:
    draw(path, prepare_render(heights_m, dx_m, dy_m, title))


def forces_png(path: Path, records: np.ndarray, title: str, lowpass_hz: float) -> None:
    draw(path, prepare_forces(records, title, lowpass_hz))


# ---- in a forked process ----------------------------------------------------------------

def _send(fd: int, obj) -> None:
    """obj pickled down fd, its length first; a message under PIPE_BUF goes in one write,
    which a pipe keeps whole when two processes write to it (the painters' replies)."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    data = struct.pack("<Q", len(data)) + data
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _recv(fd: int):
    def exact(n: int) -> bytes:
        buf = bytearray()
        while len(buf) < n:
            chunk = os.read(fd, n - len(buf))
            if not chunk:
                raise EOFError
            buf += chunk
        return bytes(buf)
    n, = struct.unpack("<Q", exact(8))
    return pickle.loads(exact(n))


def _exit_after(fn, *args) -> None:
    """In a forked child: runs fn(*args) and exits, 0 or 1 if it raised; never returns
    (the child must not go back into the parent's code)."""
    code = 0
    try:
        fn(*args)
    except BaseException:
        code = 1
    os._exit(code)


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class Painter:
    """Draws pictures in forked processes: started before the simulation, the first
    imports matplotlib while the parent computes, then forks a second (where there are two
    CPUs) that has it imported too; submit() hands the next picture to them in turn, each
    down its own pipe, finish() waits for every one and raises OSError with the message of
    the first that failed.  The painters die with their parent (PR_SET_PDEATHSIG) and are
    killed by close() when the parent is interrupted; they write nothing but the files
    they are given.  With fork=False, or where fork is not available or fails, it draws in
    the caller's process instead."""

    def __init__(self, fork: bool = True, workers: int | None = None):
        self.pid = 0
        self._jobs = 0
        if not fork:
            return
        n = max(1, min(2, _cpus() if workers is None else workers))
        try:
            jobs = [os.pipe() for _ in range(n)]
            r2, w2 = os.pipe()
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
        except (OSError, AttributeError):
            return
        if pid == 0:          # the first painter
            for _, w in jobs:
                os.close(w)
            os.close(r2)
            _exit_after(_painter, [r for r, _ in jobs], w2)
        try:   # the painters' own process group (set on both sides: no race), which
            os.setpgid(pid, pid)   # close() kills whole
        except OSError:
            pass
        for r, _ in jobs:
            os.close(r)
        os.close(w2)
        self.pid, self._from = pid, r2
        self._to = [w for _, w in jobs]
        # the jobs go down the pipes from threads, one a painter: a picture's data is
        # larger than a pipe holds, and neither the caller nor the other painter may wait
        # for a painter to take it
        import queue
        import threading
        self._q = [queue.Queue() for _ in self._to]
        self._send_error: list[BaseException] = []
        self._senders = [threading.Thread(target=self._send_all, args=(fd, q),
                                          name="painter", daemon=True)
                         for fd, q in zip(self._to, self._q)]
        for t in self._senders:
            t.start()

    def _send_all(self, fd: int, q) -> None:
        while True:
            msg = q.get()
            if msg is None:
                return
            try:
                _send(fd, msg)
            except OSError as e:   # the painter is gone: finish() says so
                self._send_error.append(e)
                return

    def submit(self, path: Path, prepared: dict) -> None:
        if not self.pid:
            draw(path, prepared)
            return
        self._q[self._jobs % len(self._q)].put(("draw", str(path), prepared))
        self._jobs += 1

    def finish(self) -> None:
        """Waits for the pictures submitted so far."""
        if not self.pid:
            return
        try:
            for q in self._q:
                q.put(("done",))
                q.put(None)
            errors = []
            for _ in range(self._jobs):
                ok, msg = _recv(self._from)
                if not ok:
                    errors.append(msg)
        except (EOFError, OSError) as e:
            errors = [f"the picture process ended early ({e.__class__.__name__})"]
        self._reap()
        if errors:
            raise OSError(errors[0])

    def close(self) -> None:
        """Stops the painters if they still run (an interrupt, an error before finish):
        their process group is killed, and close returns only when no painter is left
        (the caller removes the folder they were writing into next)."""
        if self.pid:
            group = self.pid
            try:
                os.killpg(group, signal.SIGKILL)
            except ProcessLookupError:
                pass
            for q in self._q:
                q.put(None)
            self._reap()
            import time
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:   # the second painter, reaped by init
                try:
                    os.killpg(group, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.001)

    def _reap(self) -> None:
        for t in self._senders:   # done, or failed on a killed painter's pipe (EPIPE)
            t.join(5)
        for fd in self._to + [self._from]:
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
        self.pid = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _die_with_parent() -> None:
    try:
        import ctypes
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _painter(rfds: list[int], wfd: int) -> None:
    """The first painter: matplotlib imported at once, a warm-up while no picture is
    waiting, then the second painter forked (it inherits all that) for the second pipe,
    and each one's jobs drawn, the replies down wfd."""
    try:
        os.setpgid(0, 0)   # the painters' group (the parent sets it too)
    except OSError:
        pass
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent handles Ctrl-C, then kills us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    import gc
    gc.disable()          # a short-lived drawer: matplotlib's many small objects, no cycles to
    import io             # collect before it exits
    # while the parent simulates: import matplotlib, and if no picture is waiting yet,
    # draw a small figure with the pictures' furniture (text, ticks, an image, a colour
    # bar), so that the fonts and the caches are loaded before the first real picture (if
    # one is waiting, that picture loads them: the warm-up would only add its own drawing)
    _figure((2, 1.5))
    from matplotlib.colors import LightSource  # noqa: F401
    import select
    if not select.select(rfds, [], [], 0)[0]:
        fig = _figure((2, 1.5))
        ax = fig.add_axes((0.2, 0.2, 0.6, 0.6))
        im = ax.imshow(np.zeros((2, 2)), aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label="um")
        ax.plot([0, 1], [0, 1])
        ax.set_title("warm-up")
        ax.set_xlabel("Y (mm)")
        fig.savefig(io.BytesIO(), format="png")
    second = 0
    if len(rfds) > 1:
        try:
            second = os.fork()
        except OSError:
            second = -1
        if second == 0:
            os.close(rfds[0])
            _exit_after(_second_painter, rfds[1], wfd)
    try:
        if second < 0:   # no second painter: this one takes its jobs too
            _draw_jobs(rfds[0], wfd)
            _draw_jobs(rfds[1], wfd)
        else:
            if second:
                os.close(rfds[1])
            _draw_jobs(rfds[0], wfd)
    finally:
        if second > 0:
            os.waitpid(second, 0)


def _second_painter(rfd: int, wfd: int) -> None:
    _die_with_parent()
    _draw_jobs(rfd, wfd)


def _draw_jobs(rfd: int, wfd: int) -> None:
    while True:
        msg = _recv(rfd)
        if msg[0] == "done":
            return
        _, path, prepared = msg
        try:
            draw(Path(path), prepared)
            _send(wfd, (True, ""))
        except Exception as e:   # a full disk, a read-only folder: said by the parent
            _send(wfd, (False, f"{path}: {e}"[:2000]))
