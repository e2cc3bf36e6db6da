#!/usr/bin/env bash
# run.sh -- installs a libgrind build into a scratch prefix and uses it as a downstream
# project would:
#   cmake       find_package(grind 0.1) + grind::grind, then grind::grind_static
#   pkg-config  cc main.c $(pkg-config --cflags --libs grind), run with LD_LIBRARY_PATH
#   all         both (the default)
# usage: run.sh BUILD_DIR [LIBDIR [CC [GENERATOR [MODE [FLAGS]]]]]
#   LIBDIR is the build's CMAKE_INSTALL_LIBDIR (GNUInstallDirs; "lib" if not given).
#   FLAGS go to the consumer's compile and link (a GRIND_SANITIZE build's library needs
#   "-fsanitize=address,undefined" there: the runtime first, its symbols for the static
#   library; tests/c/process.cmake passes them).
# Works in BUILD_DIR/downstream-MODE, wiped at start.  Exits non-zero on any failure.
set -euo pipefail

build=$(cd "$1" && pwd)
libdir=${2:-lib}
cc=${3:-cc}
generator=${4:-}
mode=${5:-all}
flags=${6:-}
here=$(cd "$(dirname "$0")" && pwd)
tmp=$build/downstream-$mode
prefix=$tmp/prefix

say() { printf '== %s\n' "$*"; }
die() { printf 'FAIL: %s\n' "$*" >&2; exit 1; }

rm -rf "$tmp"
mkdir -p "$tmp"

say "install $build -> $prefix"
cmake --install "$build" --prefix "$prefix" > "$tmp/install.log" ||
  { cat "$tmp/install.log"; die "cmake --install failed"; }
[ -d "$prefix/$libdir" ] || die "no $prefix/$libdir after install (LIBDIR=$libdir)"

gen_args=()
[ -n "$generator" ] && gen_args=(-G "$generator")

run_cmake() { # $1: shared | static
  local kind=$1 bdir=$tmp/build-$1 static=OFF
  [ "$kind" = static ] && static=ON
  say "find_package: configure and build ($kind)"
  cmake -S "$here" -B "$bdir" "${gen_args[@]}" -DCMAKE_C_COMPILER="$cc" \
        -DCMAKE_PREFIX_PATH="$prefix" -DGRIND_DOWNSTREAM_STATIC=$static \
        -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF -DCMAKE_C_FLAGS="$flags" \
        -DCMAKE_EXE_LINKER_FLAGS="$flags" > "$bdir.configure.log" 2>&1 ||
    { cat "$bdir.configure.log"; die "configure ($kind) failed"; }
  grep -q "grind_DIR:PATH=$prefix/" "$bdir/CMakeCache.txt" ||
    die "find_package found grind outside $prefix: $(grep grind_DIR "$bdir/CMakeCache.txt")"
  cmake --build "$bdir" > "$bdir.build.log" 2>&1 ||
    { cat "$bdir.build.log"; die "build ($kind) failed"; }
  say "run ($kind)"
  "$bdir/grind_downstream" || die "downstream program ($kind) failed"
  if [ "$kind" = static ]; then
    # (capture first: with pipefail, grep -q quitting early would SIGPIPE the writer)
    local dyn
    dyn=$(readelf -d "$bdir/grind_downstream")
    if grep -q 'NEEDED.*libgrind' <<<"$dyn"; then
      die "the grind::grind_static build still needs libgrind.so"
    fi
  else
    local deps
    deps=$(ldd "$bdir/grind_downstream")
    grep -q "$prefix/$libdir/libgrind.so" <<<"$deps" ||
      die "the shared build does not load libgrind from $prefix: $deps"
  fi
}

run_pkg_config() {
  local pcdir=$prefix/$libdir/pkgconfig odir=$tmp/pkg-config
  mkdir -p "$odir"
  [ -f "$pcdir/grind.pc" ] || die "no $pcdir/grind.pc"
  export PKG_CONFIG_PATH=$pcdir
  say "pkg-config: $(pkg-config --modversion grind), flags: $(pkg-config --cflags --libs grind)"
  local pc_prefix
  pc_prefix=$(pkg-config --variable=prefix grind)
  [ "$(realpath -m "$pc_prefix")" = "$(realpath -m "$prefix")" ] ||
    printf 'WARNING: grind.pc says prefix=%s, but it was installed under %s\n' \
           "$pc_prefix" "$prefix" >&2
  # shellcheck disable=SC2046  # the flags are meant to split
  # shellcheck disable=SC2086  # so are the extra flags
  "$cc" -std=c11 $flags "$here/main.c" -o "$odir/grind_downstream" $(pkg-config --cflags --libs grind) \
    || die "cc \$(pkg-config --cflags --libs grind) failed (grind.pc prefix=$pc_prefix)"
  say "run (pkg-config)"
  LD_LIBRARY_PATH=$prefix/$libdir "$odir/grind_downstream" || die "downstream program (pkg-config) failed"
}

case "$mode" in
  cmake) run_cmake shared; run_cmake static ;;
  pkg-config) run_pkg_config ;;
  all) run_cmake shared; run_cmake static; run_pkg_config ;;
  *) die "unknown mode $mode (cmake, pkg-config or all)" ;;
esac
say "downstream ($mode): OK"
