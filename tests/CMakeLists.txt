# Tests.  C tests mirror libgrind's sources (tests/c/test_<module>.c) and run under ctest;
# the Python tests (tests/py) run under pytest from ./grind test.
add_subdirectory(c)
