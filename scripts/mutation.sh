#!/usr/bin/env bash
# Mutation testing of the core modules with mutmut 3 (outside CI: the test suite never runs this).
#
#   scripts/mutation.sh [--worktree] [--max-children N] [--tests "PATH ..."] [MODULE.py ...]
#
# It exports the committed tree (git HEAD; --worktree: the working tree instead, uncommitted edits
# included) into a scratch copy ($MUTATION_WORK, default /tmp/mut-work, wiped first), writes the
# mutmut configuration there as setup.cfg (pyproject.toml carries none), runs `mutmut run` in it
# and prints the survivors and a per-module tally. No mutants/ folder ever appears in the repository.
# Modules default to the seven core modules below; name some to mutate only those.
#
# Tests: tests/mapping, tests/quality, tests/merge and tests/sim with -m "not slow" (a subset of the
# fast suite; --tests "PATH ..." picks others, e.g. only the test files that mirror the modules),
# less the tests that run gridmerge in a subprocess or through Ray workers: mutmut
# credits a test to a mutated function only when the function runs in the test's own process, so
# those tests could never be chosen to run against a mutant. The kill rate is thus a lower bound for
# the whole fast suite. See docs/testing.md for the last measured scores.
#
# Needs: python -m pip install "mutmut>=3,<4"   (3.10 was used)
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
WORK=${MUTATION_WORK:-/tmp/mut-work}
MAX_CHILDREN=2
FROM=head
TESTS=(tests/mapping tests/quality tests/merge tests/sim)
MODULES=()
while (($#)); do
    case $1 in
        --worktree) FROM=worktree ;;
        --max-children) MAX_CHILDREN=$2; shift ;;
        --tests) read -r -a TESTS <<<"$2"; shift ;;
        -h | --help) sed -n '2,19p' "$0"; exit 0 ;;
        *) MODULES+=("$1") ;;
    esac
    shift
done
if ((${#MODULES[@]} == 0)); then
    MODULES=(mapping/integrate.py quality/metrics.py quality/labels.py quality/score.py
             merge/rules.py merge/align.py sim/noise.py)
fi

python -c 'import mutmut, sys; sys.exit(not mutmut.__version__.startswith("3."))' \
    || { echo "mutation.sh needs mutmut 3: python -m pip install 'mutmut>=3,<4'" >&2; exit 2; }
case $WORK in /|"$REPO"|"$REPO"/*) echo "MUTATION_WORK must lie outside the repository" >&2; exit 2 ;; esac

rm -rf "$WORK"
mkdir -p "$WORK"
if [[ $FROM == head ]]; then
    git -C "$REPO" archive HEAD | tar -x -C "$WORK"
else
    tar -C "$REPO" --exclude=.git --exclude=mutants --exclude='*.egg-info' --exclude=__pycache__ \
        --exclude=.pytest_cache --exclude=.ruff_cache --exclude=.hypothesis --exclude=gridmerge-results \
        -cf - . | tar -x -C "$WORK"
fi

# Every package is a source path so that the tests import all of gridmerge from the mutants
# folder, never the editable install; only the chosen modules are mutated.
{
    echo "[mutmut]"
    # torch's thread pool does not survive a fork (the children hang): fork each mutant from a
    # server that has only collected the tests, and keep torch to one thread.
    echo "process_isolation = forkserver"
    echo "timeout_multiplier = 10.0"
    echo "source_paths ="
    printf '    %s\n' mapping sim quality merge benchmarks
    echo "only_mutate ="
    printf '    %s\n' "${MODULES[@]}"
    echo "also_copy ="
    echo "    docs"
    echo "pytest_add_cli_args_test_selection ="
    printf '    %s\n' "${TESTS[@]}"
    echo "pytest_add_cli_args ="
    printf '    %s\n' -m "not slow" -p no:cacheprovider --hypothesis-seed=0 \
        --ignore=tests/merge/test_cli_merge.py --ignore=tests/quality/test_datasets.py \
        --deselect=tests/quality/test_score.py::test_cli_score_json_and_heatmap \
        --deselect=tests/quality/test_model.py::test_cli_bad_model_is_one_line_and_exit_2
} >"$WORK/setup.cfg"

cd "$WORK"
# The real maps stay where the repository keeps them (tests/conftest.py looks beside the repo).
export GRIDMERGE_REAL_MAPS=${GRIDMERGE_REAL_MAPS:-$REPO/../shared/real_maps}
export PYTHONDONTWRITEBYTECODE=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
python -m mutmut run --max-children "$MAX_CHILDREN" || true
python -m mutmut results --all true >"$WORK/mutmut-results.txt"
grep -v ': killed$' "$WORK/mutmut-results.txt" || true
python - "$WORK/mutmut-results.txt" <<'EOF'
import collections, re, sys

tally = collections.defaultdict(collections.Counter)
for line in open(sys.argv[1]):
    m = re.match(r"\s*(\S+?)\.x(?:ǁ|_)\S*__mutmut_\d+: (.+)$", line)
    if m:
        tally[m[1]][m[2].strip()] += 1
print(f"{'module':<20} {'total':>6} {'killed':>7}  other")
for mod, c in sorted(tally.items()):
    other = ", ".join(f"{k} {v}" for k, v in sorted(c.items()) if k != "killed")
    print(f"{mod:<20} {sum(c.values()):>6} {c['killed']:>7}  {other}")
EOF
echo "results: $WORK/mutmut-results.txt; a mutant's diff: (cd $WORK && python -m mutmut show NAME)"
