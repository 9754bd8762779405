#!/usr/bin/env bash
# What the tests need beside cargo, installed once (each step is skipped when present):
# - the Python packages of tests/requirements.txt: the outside tools some tests check
#   against (rosbags, mcap, py-motmetrics);
# - Debian's PostgreSQL server, which the PostgreSQL store's tests start themselves
#   (initdb into a temporary directory, a free port on 127.0.0.1, stopped at the end).
set -euo pipefail
cd "$(dirname "$0")"
python3 -m pip install -q --disable-pip-version-check -r requirements.txt
if ! ls /usr/lib/postgresql/*/bin/initdb > /dev/null 2>&1 && [ -z "${SITETRACK_PG_BIN:-}" ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "tests/setup.sh: PostgreSQL is missing; run as root or: sudo apt-get install -y postgresql" >&2
    exit 1
  fi
  apt-get update -qq
  # The package's own cluster is not used (the tests make theirs), nor started.
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends postgresql > /dev/null
fi
