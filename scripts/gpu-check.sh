#!/usr/bin/env bash
# Superseded by the packed kit (issue 14): a bare GPU machine has no cargo, so nothing is built there.
# Here: `make gpu-pack` writes gpu-kit/; there: `gpu-kit/run.sh` (see README "Running on a GPU
# machine"). This wrapper runs the kit's runner from the repository root when the kit is present.
set -uo pipefail
cd "$(dirname "$0")/.."
if [ -x gpu-kit/run.sh ]; then exec gpu-kit/run.sh "$@"; fi
echo "gpu-check.sh: no gpu-kit/ here: run \`make gpu-pack\` first (on the build machine), carry gpu-kit/, then run gpu-kit/run.sh" >&2
exit 1
