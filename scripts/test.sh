#!/usr/bin/env bash
# Run the test suite. Creates .venv (if missing) and installs coopac with its test extras first.
#   ./scripts/test.sh          the full suite (what CI runs), on one pytest-xdist worker per core
#   ./scripts/test.sh --fast   everything but the tests marked slow (learning to thresholds, crash/resume in
#                              subprocesses, sweeps), on one pytest-xdist worker per core
#                              (COOPAC_TEST_WORKERS=N to choose): the edit-test loop; other arguments go to pytest.
#                              It compiles without most of XLA's optimisations (JAX_DISABLE_MOST_OPTIMIZATIONS=1,
#                              JAX's switch for smoke tests; =0 to compile as a run does): a cold tier compiles
#                              in less time, and the tests marked optimized (bit-identities of XLA's optimised
#                              programs) are left to the full suite, which compiles as a run does
# Tests of one xdist_group (a module's shared fixture) run on one worker: the fixture is built once.
set -euo pipefail
source "$(dirname "$0")/_venv.sh" test,ray
if [ "${1:-}" = "--fast" ]; then
  shift
  export JAX_DISABLE_MOST_OPTIMIZATIONS="${JAX_DISABLE_MOST_OPTIMIZATIONS:-1}"
  exec "$VENV/bin/python" -m pytest -q -m "not slow" -n "${COOPAC_TEST_WORKERS:-auto}" --dist loadgroup "$@"
fi
exec "$VENV/bin/python" -m pytest -q -n "${COOPAC_TEST_WORKERS:-auto}" --dist loadgroup "$@"
