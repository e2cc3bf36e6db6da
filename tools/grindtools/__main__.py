import os
import sys

from .cli import main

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
