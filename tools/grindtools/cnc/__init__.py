"""The CNC controller emulator (docs/cnc.md): a part programme in a G-code subset, read
with gcodeparser, interpolated jerk-limited with ruckig, sent as CiA 402 setpoints over
CANopen (the stock ``canopen`` master on python-can) to the drives of
daemons/canopen/drives.h, at a fixed interpolation period with SYNC.

    gcode.py    the subset: parse, refuse with file, line and word
    limits.py   the machine's limits (TOML) and the drives' supervision settings
    plan.py     block-by-block jerk-limited interpolation, sampled at the period
    master.py   the CANopen master: boot, configure, enable, the cycle thread, faults
    run.py      one run: the order of things, trajectory.csv / timing.csv / cnc.json
    cli.py      ./grind cnc

``run(programme, bus_url, out_dir, ...)`` is what ``./grind cnc`` runs (and the
co-simulation front end can): it returns the summary written to cnc.json.
"""

from .errors import CncError, CncFault, ProgrammeError

__all__ = ["run", "dry_run", "fault_reset", "Master", "CncError", "CncFault",
           "ProgrammeError", "EDS"]

_LAZY = {"run": "run", "dry_run": "run", "fault_reset": "master", "Master": "master",
         "EDS": "master"}


def __getattr__(name: str):
    """The master and the run (canopen, python-can, ruckig) load when first used, not
    when ./grind registers its subcommands: a ./grind sim does not pay for them."""
    if name in _LAZY:
        import importlib
        mod = importlib.import_module(f".{_LAZY[name]}", __name__)
        # bound here, after the import (which binds the submodule run.py to the name
        # "run"): the function wins, as with the eager "from .run import run"
        for k, m in _LAZY.items():
            if m == _LAZY[name]:
                globals()[k] = getattr(mod, k)
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
