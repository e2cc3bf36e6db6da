#!/usr/bin/env bash
# bench/compare.sh -- grind-bench-process and grind-bench-loop of two revisions, side by
# side in one run (bench/README.md).  ./grind bench --compare [options] runs it.
#
# Each revision is built (Release, Ninja, the two benchmark targets only) from `git archive
# REV` into build/bench-compare/COMMIT/{src,build}; both are kept, so the next run with the
# same commit does not rebuild.  The working tree (the default --new when it has changes)
# is built in place into build/bench-compare/worktree.  Then the two run alternately,
# base new base new ..., --rounds times, so that the machine's drift falls on both, and a
# table gives every figure's median per side, new/base, and the spread across rounds.
# The benchmarks' text output is parsed (no revision so far has a machine-readable mode):
# a row is its name and the run of numbers ending it, the columns are named from the
# header by the first row's alignment.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cache="$root/build/bench-compare"

usage() {
  cat <<'TXT'
usage: bench/compare.sh [--base REV] [--new REV] [--rounds N] [--repeat N] [--passes N]
                        [--states N] [--sparse-sim-s S] [--jobs N] [--out DIR]
Builds two revisions' grind-bench-process and grind-bench-loop and runs them alternately
(base, new, base, new, ...), then prints each figure's median per revision, new/base and
the spread across rounds (bench/README.md).
  --base REV        the reference (default: the merge-base of HEAD with origin/main, or
                    with main when there is no origin/main)
  --new REV         the candidate (default: the working tree; HEAD when it is clean)
  --rounds N        runs of each revision (default 3)
  --repeat N        grind-bench-process --repeat: runs per configuration, best kept (default 3)
  --passes N        grind-bench-process --passes (default 1)
  --states N        grind-bench-loop --states (default 1024, not the benchmark's 2048:
                    its CVODE case costs ~45 s a run here instead of ~95 s; above 1000
                    states "auto" still takes ARKODE fixed-step, as at 2048)
  --sparse-sim-s S  grind-bench-loop --sparse-sim-s (default: the benchmark's, 0.05)
  --jobs N          build jobs (default 2: the machine is shared)
  --out DIR         keep every run's output and the table in DIR (default: not kept)
Builds are cached in build/bench-compare/COMMIT (the working tree: .../worktree).
With the defaults a run takes about 5 minutes, plus about 1 to build each new revision.
TXT
}

die() { echo "compare: $*" >&2; exit 2; }
int_arg() { [[ $2 =~ ^[1-9][0-9]*$ ]] || die "$1 needs a positive integer (got '$2')"; }

base="" new="" rounds=3 repeat=3 passes=1 states=1024 sparse="" jobs=2 keep=""
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --base|--new|--rounds|--repeat|--passes|--states|--sparse-sim-s|--jobs|--out)
      [ $# -ge 2 ] || die "$1 needs a value"
      case "$1" in
        --base) base=$2 ;;
        --new) new=$2 ;;
        --rounds) int_arg "$1" "$2"; rounds=$2 ;;
        --repeat) int_arg "$1" "$2"; repeat=$2 ;;
        --passes) int_arg "$1" "$2"; passes=$2 ;;
        --states) int_arg "$1" "$2"; states=$2 ;;
        --sparse-sim-s) [[ $2 =~ ^[0-9]*\.?[0-9]+$ ]] || die "--sparse-sim-s needs seconds"; sparse=$2 ;;
        --jobs) int_arg "$1" "$2"; jobs=$2 ;;
        --out) keep=$2 ;;
      esac
      shift 2 ;;
    *) usage >&2; exit 2 ;;
  esac
done

cd "$root"
git rev-parse --git-dir >/dev/null 2>&1 || die "$root is not a git checkout"
commit_of() { git rev-parse --verify --quiet "$1^{commit}" || die "no such revision: $1"; }

if [ -z "$base" ]; then
  main=main
  git rev-parse --verify --quiet origin/main >/dev/null && main=origin/main
  base_id=$(git merge-base HEAD "$main") || die "no merge-base of HEAD and $main; give --base"
  base_what="merge-base of HEAD and $main"
else
  base_id=$(commit_of "$base")
  base_what=$base
fi
if [ -z "$new" ]; then
  if [ -z "$(git status --porcelain --untracked-files=no)" ]; then
    new_id=$(commit_of HEAD)
    new_what="HEAD, the working tree has no changes"
  else
    new_id=worktree
    new_what="the working tree: HEAD $(git rev-parse --short HEAD) + changes"
  fi
else
  new_id=$(commit_of "$new")
  new_what=$new
fi

# Scratch: the runs' output (and the table); removed whatever happens.
scratch=$(mktemp -d "${TMPDIR:-/tmp}/grind-compare.XXXXXX")
cleanup() { rm -rf "$scratch"; }
trap cleanup EXIT
trap 'exit 130' INT TERM
mkdir -p "$cache"

label_of() {  # commit (or "worktree") -> a short readable label
  if [ "$1" = worktree ]; then echo "worktree"; else git rev-parse --short=10 "$1"; fi
}

# Builds the benchmarks of one commit (or the working tree); prints the build directory.
# The cache directory is locked while it is being built (two runs at once take turns).
build_rev() {
  local id=$1 dir="$cache/$1" src bdir fd
  mkdir -p "$dir"
  exec {fd}>"$dir/.lock"
  flock "$fd"
  if [ "$id" = worktree ]; then
    src=$root
  else
    src=$dir/src
    rm -rf "$dir"/src.??????  # left by an interrupted extraction
    if [ ! -d "$src" ]; then  # extracted aside, then renamed: a src/ is always complete
      local tmp
      tmp=$(mktemp -d "$dir/src.XXXXXX")
      git archive --format=tar "$id" | tar -x -C "$tmp" || { rm -rf "$tmp"; die "git archive $id failed"; }
      mv "$tmp" "$src"
    fi
  fi
  bdir=$dir/build
  if [ ! -f "$bdir/build.ninja" ]; then
    cmake -S "$src" -B "$bdir" -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DGRIND_BUILD_TESTS=OFF -DGRIND_BUILD_BENCH=ON >"$dir/configure.log" 2>&1 || {
      tail -n 30 "$dir/configure.log" >&2
      die "configuring $(label_of "$id") failed (log: $dir/configure.log)"
    }
  fi
  cmake --build "$bdir" --target grind-bench-process grind-bench-loop -- -j"$jobs" \
    >"$dir/build.log" 2>&1 || {
    tail -n 30 "$dir/build.log" >&2
    die "building $(label_of "$id") failed (log: $dir/build.log)"
  }
  exec {fd}>&-
  echo "$bdir"
}

# CPU busy and steal shares between two /proc/stat samples (all CPUs).
cpu_sample() { head -n 1 /proc/stat 2>/dev/null || echo "cpu 0 0 0 0 0 0 0 0"; }
cpu_shares() {
  # user nice system idle iowait irq softirq steal
  awk -v a="$1" -v b="$2" 'BEGIN {
    na = split(a, x, " "); split(b, y, " "); tot = 0
    for (i = 2; i <= 9 && i <= na; i++) { d[i] = y[i] - x[i]; tot += d[i] }
    if (tot <= 0) { print "-"; exit }
    printf "CPU busy %.0f %%, steal %.1f %%", 100 * (tot - d[5] - d[6]) / tot, 100 * d[9] / tot }'
}

base_label=$(label_of "$base_id")
new_label=$(label_of "$new_id")
t_start=$(date +%s)
echo "compare: base $base_label ($base_what), new $new_label ($new_what)" >&2
echo "compare: building base $base_label ..." >&2
base_build=$(build_rev "$base_id")
if [ "$new_id" = "$base_id" ]; then
  new_build=$base_build
else
  echo "compare: building new $new_label ..." >&2
  new_build=$(build_rev "$new_id")
fi
t_built=$(date +%s)

runs=$scratch/runs
mkdir -p "$runs"
process_args=(--repeat "$repeat" --passes "$passes")
loop_args=(--states "$states")
[ -n "$sparse" ] && loop_args+=(--sparse-sim-s "$sparse")

run_side() {  # side round build-dir
  local side=$1 r=$2 b=$3 f
  for bench in process loop; do
    f=$runs/$side.$r.$bench.txt
    local args=("${process_args[@]}")
    [ "$bench" = loop ] && args=("${loop_args[@]}")
    if ! "$b/bench/grind-bench-$bench" "${args[@]}" >"$f" 2>&1; then
      cat "$f" >&2
      echo "compare: grind-bench-$bench of $side ($b) failed in round $r" >&2
      exit 1
    fi
  done
}

load_start=$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo "-")
cpu0=$(cpu_sample)
for r in $(seq 1 "$rounds"); do
  echo "compare: round $r/$rounds: base" >&2
  run_side base "$r" "$base_build"
  echo "compare: round $r/$rounds: new" >&2
  run_side new "$r" "$new_build"
done
cpu1=$(cpu_sample)
load_end=$(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo "-")
t_end=$(date +%s)

same=""
[ "$new_id" = "$base_id" ] && same=1
{
  echo "bench/compare.sh, $(date -u '+%Y-%m-%d %H:%M UTC'), $(nproc) CPUs"
  echo "base: $base_label $(git log -1 --format=%s "$base_id" | cut -c1-70)"
  if [ "$new_id" = worktree ]; then
    echo "new:  $new_what"
  else
    echo "new:  $new_label $(git log -1 --format=%s "$new_id" | cut -c1-70)"
  fi
  [ -n "$same" ] && echo "(the same revision twice, the same binaries: the ratios show the noise floor)"
  echo "$rounds rounds, base new alternating; grind-bench-process ${process_args[*]};" \
       "grind-bench-loop ${loop_args[*]}"
  echo "load average $load_start at the start, $load_end at the end; $(cpu_shares "$cpu0" "$cpu1");" \
       "build $((t_built - t_start)) s, runs $((t_end - t_built)) s"
  echo
  python3 - "$runs" "$rounds" <<'PY'
import math, os, re, statistics, sys

runs, rounds = sys.argv[1], int(sys.argv[2])

def number(tok):
    try:
        return float(tok)
    except ValueError:
        return None

def table(text, first_word):
    """The rows of the table whose header line starts with first_word: {name: {column: value}},
    and notes (rows flagged after their numbers, warning lines).  A row is its name and the
    run of numbers that ends it (a parenthesised remark after them is dropped).  Column
    names come from the header: its labels are right-aligned to the first row's numbers."""
    lines = text.splitlines()
    for i, head in enumerate(lines):
        if head.split()[:1] == [first_word]:
            break
    else:
        return None, ["no table headed '%s'" % first_word]
    labels, rows, notes = None, {}, []
    for line in lines[i + 1:]:
        if not line.strip():
            break
        body = re.sub(r"\s*\([^()]*\)\s*$", "", line.rstrip())   # "(0.050 s simulated; ...)"
        flag = ""
        m = re.search(r"\s{2,}([A-Z][A-Z ]+)$", body)               # "  STEP FAILED"
        if m:
            flag, body = m.group(1), body[:m.start()]
        toks = list(re.finditer(r"\S+", body))
        k = len(toks)
        while k > 1 and number(toks[k - 1].group()) is not None:
            k -= 1
        vals = [number(t.group()) for t in toks[k:]]
        if not vals:
            continue                                                # e.g. "... not made: ..."
        name = body[:toks[k].start()].strip()
        if labels is None:
            start = re.match(r"\s*\S+", head).end()
            labels = []
            for t in toks[k:]:
                labels.append(head[start:t.end()].strip())
                start = t.end()
        if len(vals) != len(labels):
            notes.append("row '%s' has %d numbers, the header %d" % (name, len(vals), len(labels)))
            continue
        rows[name] = dict(zip(labels, vals))
        if flag:
            notes.append("%s: %s" % (name, flag))
    notes += [l.strip() for l in lines if l.startswith("WARNING")]
    return rows, notes

# The figures, in the table's order: (bench, figure, better).  "x rigid" is recomputed from
# the wall-per-simulated-second columns (4 decimals; the printed ratio has 2); the first
# row of each table is the reference, its own ratio (1) is left out.
kinds = [("process", "sim/wall", "higher"), ("process", "x rigid", "lower"),
         ("loop", "wall/sim", "lower"), ("loop", "x rigid", "lower")]
titles = {"sim/wall": "simulated s per wall s, higher is faster",
          "wall/sim": "wall s per simulated s, lower is faster",
          "x rigid": "wall time per simulated s over the rigid case's, lower is cheaper"}

def per_sim(cols):  # wall s per simulated s
    if cols.get("sim s") and "wall s" in cols:
        return cols["wall s"] / cols["sim s"]
    return cols.get("wall/sim")

def figures(bench, rows):
    out = {}
    first = next(iter(rows.values()), None)
    for j, (name, cols) in enumerate(rows.items()):
        w, w0 = per_sim(cols), per_sim(first)
        if bench == "process" and w:
            out[("sim/wall", name)] = 1 / w
        if bench == "loop" and w is not None:
            out[("wall/sim", name)] = w
        if j > 0:
            out[("x rigid", name)] = w / w0 if w is not None and w0 else cols.get("x rigid")
    return {k: v for k, v in out.items() if v is not None}

values = {}      # (bench, figure, row) -> side -> [one per round]
rows_seen = {"process": [], "loop": []}
notes = []
for side in ("base", "new"):
    for r in range(1, rounds + 1):
        for bench, word in (("process", "configuration"), ("loop", "case")):
            path = os.path.join(runs, "%s.%d.%s.txt" % (side, r, bench))
            with open(path) as f:
                rows, n = table(f.read(), word)
            rows = rows or {}
            notes += ["%s round %d, grind-bench-%s: %s" % (side, r, bench, x) for x in n]
            for name, cols in rows.items():
                if name not in rows_seen[bench]:
                    rows_seen[bench].append(name)
                if cols.get("warn"):
                    notes.append("%s round %d: %s: %d warnings" % (side, r, name, cols["warn"]))
            for (fig, name), v in figures(bench, rows).items():
                values.setdefault((bench, fig, name), {"base": [], "new": []})[side].append(v)

def fmt(v):
    if v is None or math.isnan(v):
        return "-"
    a = abs(v)
    return "%.0f" % v if a >= 1000 else "%.1f" % v if a >= 100 else "%.2f" % v if a >= 10 \
        else "%.3f" % v if a >= 0.1 else "%.4f" % v

def spread(xs):  # (max - min) / median, percent
    if len(xs) < 2:
        return None
    med = statistics.median(xs)
    return 100 * (max(xs) - min(xs)) / med if med else None

pct = lambda s: "-" if s is None else "%.1f%%" % s

T975 = [(1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (5, 2.571), (6, 2.447), (7, 2.365),
        (8, 2.306), (9, 2.262), (10, 2.228), (12, 2.179), (15, 2.131), (20, 2.086),
        (30, 2.042), (60, 2.000)]

def verdict_of(b, n, better):
    """Welch's t-test on the logarithms of the rounds' figures, two-sided 5 %: "noise" when
    the two revisions cannot be told apart from their own scatter."""
    if not b or not n:
        return "only in " + ("new" if n else "base")
    if len(b) < 2 or len(n) < 2:
        return "(1 round)"
    if min(b + n) <= 0:
        return "-"
    lb, ln = [math.log(x) for x in b], [math.log(x) for x in n]
    d = statistics.mean(ln) - statistics.mean(lb)
    vb, vn = statistics.variance(lb) / len(lb), statistics.variance(ln) / len(ln)
    if vb + vn == 0:
        t, crit = (math.inf if d else 0.0), 0.0
    else:
        df = (vb + vn) ** 2 / (vb ** 2 / (len(lb) - 1) + vn ** 2 / (len(ln) - 1))
        crit = next((c for k, c in reversed(T975) if k <= df), T975[0][1]) if df < 120 else 1.96
        t = d / math.sqrt(vb + vn)
    if abs(t) <= crit:
        return "noise"
    return "better" if (d > 0) == (better == "higher") else "worse"
rowfmt = "%-44s %9s %9s %8s %7s %7s  %s"
print(rowfmt % ("figure", "base", "new", "new/base", "spread", "spread", "verdict"))
print(rowfmt % ("", "median", "median", "", "base", "new", ""))
for bench, fig, better in kinds:
    keys = [(bench, fig, name) for name in rows_seen[bench] if (bench, fig, name) in values]
    if not keys:
        continue
    print("grind-bench-%s %s (%s):" % (bench, fig, titles[fig]))
    for key in keys:
        b, n = values[key]["base"], values[key]["new"]
        bm = statistics.median(b) if b else None
        nm = statistics.median(n) if n else None
        ratio = nm / bm if bm and nm is not None else None
        verdict = verdict_of(b, n, better)
        print(rowfmt % ("  " + key[2], fmt(bm), fmt(nm), "-" if ratio is None else "%.3f" % ratio,
                        pct(spread(b)), pct(spread(n)), verdict))
print()
print("spread: (max - min) / median over a side's rounds.  verdict: Welch's t-test on the")
print("logarithms of the rounds' figures (5 %, two-sided): noise when the revisions cannot")
print("be told apart from their scatter, else better / worse for new.")
for x in dict.fromkeys(notes):
    print("note: " + x)
PY
} | tee "$scratch/table.txt"

if [ -n "$keep" ]; then
  mkdir -p "$keep"
  cp "$runs"/*.txt "$scratch/table.txt" "$keep"/
  echo "compare: outputs in $keep" >&2
fi
