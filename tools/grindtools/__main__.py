import os
import sys

# numpy's OpenBLAS on one thread, unless the caller says otherwise (before numpy loads):
# the tools' linear algebra is small, a thread pool of one per CPU only spins beside the
# simulation, the pictures and the writers (0.2-0.3 s of CPU in a ./grind sim of the
# reference pass, bench/README.md), and a sum's digits do not depend on the thread count
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .cli import main  # noqa: E402

code = main()
if code == 130:
    # Interrupted, cleaned up and said so: exit 130 now.  A KeyboardInterrupt that came
    # while C code was running Python (an import, ctypes) can leave CPython's "unhandled
    # KeyboardInterrupt" mark set although it was caught, and the interpreter would then
    # kill itself with SIGINT at exit (status -2 instead of 130).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
sys.exit(code)
