#!/usr/bin/env bash
# The browser tests (tests/browser) drive Debian's Chromium at /usr/bin/chromium through
# Playwright's Python package (installed by the `test` extra); Playwright's own browser download
# (`playwright install`) is never used. Install Chromium when it is missing and we are root.
# Without it the browser tests skip and say why.
set -euo pipefail
[ -x /usr/bin/chromium ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "forcelab: installing Debian's chromium for the browser tests (first run only)" >&2
  if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }; then
    echo "forcelab: WARNING: could not install chromium; the browser tests will skip" >&2
  fi
else
  echo "forcelab: WARNING: /usr/bin/chromium is missing and this is not root;" \
       "install it (apt-get install chromium) or the browser tests skip" >&2
fi
