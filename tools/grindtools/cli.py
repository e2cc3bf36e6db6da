"""The Python side of ./grind: subcommands that run on the built library.

./grind (a shell script at the repository root) installs and builds what is missing, then
hands these subcommands to ``python -m grindtools``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import config as cfgmod

# Command-line flags for the most used keys: flag -> section.key.  Any other key can be set
# with --set section.key=value.
FLAGS = {
    "--infeed-mm": "programme.infeed_mm",
    "--table-speed-m-per-min": "programme.table_speed_m_per_min",
    "--wheel-rpm": "wheel.speed_rpm",
    "--dx-mm": "grid.dx_mm",
    "--dy-mm": "grid.dy_mm",
    "--dt-s": "grid.dt_s",
    "--passes": "programme.passes",
    "--spark-out-passes": "programme.spark_out_passes",
    "--cross-feed-mm": "programme.cross_feed_mm",
    "--return-stroke-s": "programme.return_stroke_s",
    "--contact-stiffness-N-per-um": "force.contact_stiffness_N_per_um",
    "--workpiece-length-mm": "workpiece.length_mm",
    "--workpiece-width-mm": "workpiece.width_mm",
    "--record-every": "output.record_every",
    "--machine": "machine.file",
    "--unbalance-um": "effects.unbalance.eccentricity_um",
}
# Flags that also switch their effect on.
ENABLES = {"--unbalance-um": "effects.unbalance.enabled"}


def _sim_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim", help="run a pass or a programme of passes (rigid, or a machine file's structure)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Grind a programme of table strokes (along Y), cross-feed steps (along X) between\n"
            "strokes, infeed per level and spark-out strokes (with --return-stroke-s T and\n"
            "--set programme.alternate=false: a measured campaign's +Y passes, the wheel\n"
            "lifted and the table back at the start in T s between them), and write:\n"
            "  DIR/forces.csv     time series, units in the column names\n"
            "  DIR/summary.json   steady-state means (fn_mean_N, ft_mean_N, torque_mean_Nm,\n"
            "                     mrr_mean_mm3_per_s), removed_volume_mm3, per-pass figures\n"
            "  DIR/surface.gsf    final z-buffer (Gwyddion Simple Field, metres)\n"
            "  DIR/surface.x3p    the same, ISO 25178-72 (opens in surfalize, MountainsMap); the\n"
            "                     ISO 25178 Sa, Sq, Sz ... of the ground region in summary.json\n"
            "  DIR/surface.png    picture of it; surface_render.png a shaded relief (Fig. 6)\n"
            "  DIR/waviness.csv   waviness profile along Y (ISO 16610-21 Gaussian filter),\n"
            "                     its Wt and Wa in summary.json; waviness.png\n"
            "  DIR/forces.png     forces: raw and the 40 Hz low-pass view (paper §4.2)\n"
            "With --machine FILE the machine's compliance closes the loop (docs/machine.md);\n"
            "[effects.NAME] sections switch on the library's effects (wheel unbalance,\n"
            "run-out, feed drives, thermal growth ...: ./grind effects lists them).\n"
            "Configuration: params/default.toml, then each --config FILE, then flags.\n"
            "Nothing is written before the whole configuration is valid."),
    )
    add_config_arguments(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    p.add_argument("--no-pictures", action="store_true",
                   help="skip the PNG pictures, which gnuplot draws (the other files are "
                   "written as always)")
    p.add_argument("--motion", metavar="FILE",
                   help="run the motion a CNC commanded (the cnc_periods.csv of ./grind cosim "
                        "--cnc, grind-dynamicsd --cnc-log) instead of the programme: the same "
                        "records and surface, offline (docs/canopen.md)")
    c = p.add_argument_group(
        "synthetic identification campaign",
        "--table1-campaign runs the paper's whole Table 1 plan (48 single passes) instead, one "
        "run folder per pass in DIR plus gauge.csv with the actual infeeds, for ./grind "
        "identify (the same as ./grind identify --make-campaign DIR; docs/identify.md)")
    c.add_argument("--table1-campaign", action="store_true", help="run the Table 1 plan")
    c.add_argument("--campaign-noise", type=float, default=0.02,
                   help="pass-to-pass relative scatter of the forces (default 0.02)")
    c.add_argument("--campaign-machine-stiffness-N-per-um", type=float, default=float("inf"),
                   help="static stiffness of the simulated machine (default inf: rigid)")
    c.add_argument("--campaign-seed", type=int, default=1, help="random seed (default 1)")
    p.set_defaults(func=cmd_sim)


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """The configuration layers' options (read back by overrides_from) and --out, shared
    by ./grind sim and ./grind cosim."""
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="TOML file overriding the defaults (repeatable; later ones win)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any key, e.g. --set force.mu=1.9")
    for flag, key in FLAGS.items():
        p.add_argument(flag, dest=key, metavar="VALUE", help=f"sets {key}")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")


def overrides_from(args: argparse.Namespace) -> list[tuple[str, str, str]]:
    out = []
    for flag, key in FLAGS.items():
        v = getattr(args, key)
        if v is not None:
            out.append((f"flag {flag}", key, v))
            if flag in ENABLES:
                out.append((f"flag {flag}", ENABLES[flag], "true"))
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq or "." not in key:
            raise cfgmod.ConfigError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        out.append((f"--set {key}", key.strip(), value.strip()))
    return out


def write_run_files(tmp: Path, res, summ: dict, cfg: cfgmod.Config, label: str = "",
                    pictures: bool = True) -> None:
    """The files of a run (./grind sim and ./grind cosim write the same): forces.csv,
    summary.json (with the ISO 25178 height parameters of the ground region added to
    summ), surface.gsf, surface.x3p, waviness.csv and the pictures (surface, shaded
    relief, forces, waviness); label is added to the pictures' titles.  The pictures are
    drawn by gnuplot processes (plots.Painter) while this one writes the files."""
    from . import outputs, plots
    w = outputs.waviness_of(res)
    painter = plots.Painter() if pictures else None
    try:
        _write_run_files(tmp, res, summ, cfg, label, w, painter)
    except BaseException:
        # the pictures' processes stop before anything else happens: the caller's staging
        # folder (outputs.staged) is removed next, and a gnuplot still writing into it
        # would leave it half removed
        if painter is not None:
            painter.close()
        raise


def _write_run_files(tmp: Path, res, summ: dict, cfg: cfgmod.Config, label: str, w,
                     painter) -> None:
    import threading
    import numpy as np
    from . import outputs, plots
    dx, dy = res.si["dx_m"], res.si["dy_m"]
    # surface.x3p (zlib, the longest) and forces.csv (the library's formatting) let go of
    # the interpreter: each is written by a thread, started first, while this one hands
    # the pictures to gnuplot and writes the rest
    failed: list[BaseException] = []

    def job(fn, *a):
        def run():
            try:
                fn(*a)
            except BaseException as e:   # said by the main thread
                failed.append(e)
        t = threading.Thread(target=run, name=str(a[0].name))
        t.start()
        return t
    h32 = np.ascontiguousarray(res.heights_m, dtype="<f4")   # what both surface files hold
    threads = [job(outputs.write_x3p, tmp / "surface.x3p", h32, dx, dy,
                   f"libgrind surface{label}"),
               job(outputs.write_forces_csv, tmp / "forces.csv", res.records)]
    try:
        if painter is not None:
            zr = plots.reduced(res.heights_m)    # the picture's grid, once for both
            painter.submit(tmp / "surface_render.png", plots.prepare_render(
                res.heights_m, dx, dy, "ground surface, shaded relief" + label, zr))
            painter.submit(tmp / "surface.png", plots.prepare_surface(
                res.heights_m, dx, dy, "ground surface (height relative to the original top face)"
                + label, zr))
            # each picture's gnuplot starts as it is submitted: the longest (the relief) first
            if w is not None:
                painter.submit(tmp / "waviness.png", plots.prepare_waviness(
                    w, summ["waviness"]["profile_x_mm"], "waviness profile along Y" + label))
            painter.submit(tmp / "forces.png", plots.prepare_forces(
                res.records, "process-frame forces (normal Fn, tangential Ft)" + label,
                cfg["view"]["lowpass_hz"]))
        summ.update(outputs.areal_parameters(res))
        outputs.write_json(tmp / "summary.json", summ)
        outputs.write_gsf(tmp / "surface.gsf", h32, dx, dy, f"libgrind surface{label}")
        if w is not None:
            outputs.write_waviness_csv(tmp / "waviness.csv", w)
    finally:
        # every writer joined, an interrupt or not: none may go on writing into tmp
        stopped = None
        for t in threads:
            while t.is_alive():
                try:
                    t.join()
                except KeyboardInterrupt as e:   # raised once they are all done
                    stopped = stopped or e
        if stopped is not None:
            raise stopped
    if failed:
        raise failed[0]
    if painter is not None:
        painter.finish()


def cmd_sim(args: argparse.Namespace) -> int:
    from . import outputs, sim
    if args.table1_campaign:
        from . import campaign
        campaign.make(Path(args.out), noise=args.campaign_noise,
                      machine_stiffness_N_per_um=args.campaign_machine_stiffness_N_per_um,
                      seed=args.campaign_seed, config_files=args.config,
                      progress=not args.quiet)
        if not args.quiet:
            print(f"sim: Table 1 campaign (48 passes) in {args.out}/; identify it with "
                  f"./grind identify {args.out} --gauge {args.out}/gauge.csv")
        return 0

    cfg = cfgmod.load(args.config, overrides_from(args))
    out = outputs.check_out(args.out)   # before anything runs
    from . import plots
    if not args.no_pictures:
        plots.gnuplot()                 # so is a missing gnuplot
    if args.motion:
        from . import motion
        return motion.cmd_sim_motion(args, cfg)
    outputs.preload_x3p()   # beside the simulation, not after it
    t0 = time.perf_counter()
    res = sim.run(cfg, progress=False if args.quiet else None)
    wall = time.perf_counter() - t0
    summ = outputs.summary(res)
    summ["wall_time_s"] = wall

    def write(tmp: Path) -> None:
        write_run_files(tmp, res, summ, cfg, "", not args.no_pictures)

    outputs.staged(out, write)
    if not args.quiet:
        fmt = lambda v, f: "n/a" if v is None else format(v, f)
        print(f"sim: {summ['steps']} steps ({summ['simulated_time_s']:.3f} s simulated) in "
              f"{wall:.2f} s; Fn = {fmt(summ['fn_mean_N'], '.2f')} N, "
              f"Ft = {fmt(summ['ft_mean_N'], '.2f')} N, "
              f"removed {summ['removed_volume_mm3']:.2f} mm^3 -> {out}/")
    return 0


def effects_toml() -> str:
    """The [effects.NAME] sections with their defaults, units, ranges and help, as the
    library's registry has them (grind/effect.h): the part of the defaults that
    params/default.toml does not write again."""
    from . import native
    lines = ["# The effects of this build of libgrind (grind/effect.h), in the order the loop",
             "# applies them, with their defaults; each is off until enabled = true.", ""]
    for e in native.effects():
        lines += [f"# {e.summary}", f"[effects.{e.name}]", "enabled = false"]
        for q in e.params:
            v = f'"{q.choices[int(q.default)]}"' if q.choices else repr(q.default)
            lines.append(f"{q.key + ' = ' + v:<32} # {q.help}; {q.allowed()}")
        lines.append("")
    return "\n".join(lines)


def cmd_effects(args: argparse.Namespace) -> int:
    print(effects_toml(), end="")
    return 0


def _interrupt_on_signals() -> None:
    """SIGTERM and SIGHUP interrupt a command as Ctrl-C does (KeyboardInterrupt), so that
    its clean-up runs: staging folders removed, children stopped, an earlier result kept."""
    import signal

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)
    for s in (signal.SIGTERM, signal.SIGHUP):
        try:
            signal.signal(s, raise_interrupt)
        except (ValueError, OSError):   # not the main thread: leave it
            pass


def main(argv: list[str] | None = None) -> int:
    _interrupt_on_signals()     # first: a signal while the subcommands load is an interrupt too
    try:
        return _run(argv)
    except KeyboardInterrupt as e:
        why = f" ({e.args[0]})" if e.args else ""
        print(f"grind: interrupted{why} while starting; nothing was written", file=sys.stderr)
        return 130


# The subcommands defined elsewhere, by the module that registers each.  A command line
# that names one loads only its module: a ./grind sim does not import the identification,
# gap, CNC, co-simulation and sweep tools (15-25 ms of its start, 60 ms where their
# bytecode must be compiled); any other (no command, --help, a misspelling) loads them
# all, for the full list.
_COMMANDS = {"identify": ".identify", "cosim": ".cosim", "gap": ".gap.cli",
             "gap-make": ".gap.make", "cnc": ".cnc.cli", "sweep": ".sweep"}


def _run(argv: list[str] | None) -> int:
    import importlib
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(prog="grind", description="libgrind tools (see ./grind --help)")
    sub = ap.add_subparsers(dest="command", required=True)
    known = ("sim", "effects", *_COMMANDS)
    wanted = {argv[0]} if argv and argv[0] in known else set(known)
    if "sim" in wanted:
        _sim_parser(sub)
    if "effects" in wanted:
        e = sub.add_parser(
            "effects", help="list the library's effects and their parameters as TOML",
            description="Prints every effect this build of libgrind has, as the "
            "[effects.NAME] sections of a configuration with their defaults, units and allowed "
            "ranges (copy one into a --config file and set enabled = true).")
        e.set_defaults(func=cmd_effects)
    for name, module in _COMMANDS.items():
        if name in wanted:
            importlib.import_module(module, __package__).register(sub)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except cfgmod.ConfigError as e:
        print(f"grind {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # native.GrindError: the library refused a value
        print(f"grind {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        why = f" ({e.args[0]})" if e.args else ""
        print(f"grind {args.command}: interrupted{why}; nothing was written, an earlier result "
              "in --out is untouched", file=sys.stderr)
        return 130
