# Tests.  C tests mirror libgrind's sources (tests/c/test_<module>.c) and run under ctest;
# the Python tests (tests/py) run under pytest from ./grind test.
add_subdirectory(c)
# Fuzz targets (tests/fuzz/README.md): their seeds replayed under ctest.
add_subdirectory(fuzz)
