#!/usr/bin/env bash
# Make .venv and install ForceLab into it (editable), once; again whenever pyproject.toml changes.
# Usage: scripts/bootstrap.sh [EXTRA]   e.g. `scripts/bootstrap.sh test` adds the test tools.
# Needs only python3 (3.11+) with pip; installs Debian's python3-venv if the venv module is missing.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$root/.venv"
extra=${1:-}
stamp="$venv/.installed${extra:+-$extra}"

if [ ! -x "$venv/bin/python" ]; then
  echo "forcelab: creating $venv (first run only)" >&2
  if ! python3 -m venv "$venv" 2>/dev/null; then
    rm -rf "$venv"
    apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
    python3 -m venv "$venv"
  fi
fi
if [ ! -f "$stamp" ] || [ "$root/pyproject.toml" -nt "$stamp" ]; then
  echo "forcelab: installing the package${extra:+ with [$extra]} (first run: a few minutes)" >&2
  "$venv/bin/python" -m pip install -q --upgrade pip
  "$venv/bin/python" -m pip install -q -e "$root${extra:+[$extra]}"
  touch "$stamp"
fi
